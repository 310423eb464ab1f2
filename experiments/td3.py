"""Reproduce TD3 with the shield and the discrete SAC's reward and features, five seeds end to end:
every seed trained, one chosen on the validation sets, every seed scored once on the test sets (the
same as ``bearingrl recipe td3_entropy_shield``; the recipe files are in
bearingrl/configs/recipes/).

OMP_NUM_THREADS=1 python experiments/td3.py [--recipe NAME] [--dry-run] [--stages train,validate,test]
    [--workers N] [--train-set key=value ...]

``--dry-run`` prints every step as a command; running it again continues where it stopped.
One training run instead: ``bearingrl train td3 [--config NAME] [key=value ...]``.
"""

from __future__ import annotations

import sys

from bearingrl.cli.recipe import main_for

RECIPES = ("td3_entropy_shield", "td3_entropy_shield_project")


def main(argv: list[str] | None = None) -> int:
    return main_for(RECIPES, argv)


if __name__ == "__main__":  # torchrl uses the spawn start method: keep the guard
    sys.exit(main())
