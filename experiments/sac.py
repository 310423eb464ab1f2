"""Reproduce the shipped discrete SACs (pretrained:sac_entropy_shield_avg5; --recipe
sac_entropy_shield_front_back for the front/back one) and the continuous SAC (--recipe
csac_entropy_shield_project) end to end: every seed trained, one chosen on the validation sets,
every seed scored once on the test sets (the same as ``bearingrl recipe sac_entropy_shield``; the
recipe files are in bearingrl/configs/recipes/).

OMP_NUM_THREADS=1 python experiments/sac.py [--recipe NAME] [--dry-run] [--stages train,validate,test]
    [--workers N] [--train-set key=value ...]

``--dry-run`` prints every step as a command; running it again continues where it stopped.
One training run instead: ``bearingrl train sac [--config NAME] [key=value ...]``.
"""

from __future__ import annotations

import sys

from bearingrl.cli.recipe import main_for

RECIPES = ("sac_entropy_shield", "sac_entropy_shield_front_back", "csac_entropy_shield_project")


def main(argv: list[str] | None = None) -> int:
    return main_for(RECIPES, argv)


if __name__ == "__main__":  # torchrl uses the spawn start method: keep the guard
    sys.exit(main())
