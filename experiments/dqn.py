"""Train DQN on the radiolocation env (same as `bearingrl train dqn`).

OMP_NUM_THREADS=1 python experiments/dqn.py [--config bearingrl/configs/dqn.yaml] [key=value ...] [--resume RUN_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

from bearingrl.cli.train import main_for

CONFIG = Path(__file__).resolve().parents[1] / "bearingrl" / "configs" / "dqn.yaml"


def main(argv: list[str] | None = None) -> int:
    return main_for("dqn", argv, default_config=str(CONFIG))


if __name__ == "__main__":  # torchrl uses the spawn start method: keep the guard
    sys.exit(main())
