"""``bearingrl recipe NAME``: a shipped recipe end to end, as its zoo card says it was made.

Trains every seed of the recipe (``--workers`` at a time, one process each), exports each
seed's averaged weights, scores all seeds as one seed group against greedy on the validation
suite, chooses one seed by the recipe's rule, and scores every seed again, once, on the test
suite: the algorithm-level result and the chosen network side by side in ``OUT/recipe.md``.
Running the same command again continues where it stopped. ``--stages`` runs only some stages
(``train``, ``validate``, ``test``). Shipped recipes: ``bearingrl/configs/recipes/``
(``bearingrl recipe --list``). A recipe takes hours on a 2-core machine: 5 seeds of about 30
minutes of training each, two at a time, then about an hour of evaluation.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from bearingrl.cli.common import UsageError, command_line, describe, positive_int, writable_folder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument("recipe", nargs="?", help="a shipped recipe name or a recipe YAML file")
    parser.add_argument("--list", action="store_true", help="list the shipped recipes and exit")
    parser.add_argument("--out", default=None, help="the recipe's folder (default: runs/recipes/NAME)")
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=2,
        help="seeds trained at once, and evaluation worker processes (default: 2)",
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="print each step as a command (the done ones marked) and exit"
    )
    parser.add_argument(
        "--stages", default="train,validate,test", help="comma-separated stages to run (default: all three, in order)"
    )
    parser.add_argument(
        "--train-set", action="append", default=[], metavar="key=value", help="a training override for every seed"
    )
    parser.add_argument(
        "--episodes", type=positive_int, default=None, help="episodes per evaluation world (a smoke test)"
    )
    parser.add_argument("--chunk-size", type=positive_int, default=None, help="episodes per batched env in evaluation")
    parser.add_argument(
        "--eval-set",
        action="append",
        default=[],
        metavar="key=value",
        help="an EnvConfig override of the evaluation worlds",
    )


def main_for(recipes: Sequence[str], argv: list[str] | None = None) -> int:
    """Entry point of the ``experiments/<algorithm>.py`` scripts: ``bearingrl recipe`` for one of
    ``recipes`` (the first unless ``--recipe NAME`` picks another), every other option as
    ``bearingrl recipe`` takes it."""
    from bearingrl.cli import main

    picker = argparse.ArgumentParser(add_help=False)  # --help passes on to bearingrl recipe
    picker.add_argument("--recipe", choices=list(recipes), default=recipes[0])
    try:
        picked, rest = picker.parse_known_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as stop:  # an unknown --recipe: argparse has said which ones there are
        return int(stop.code or 2)
    if "-h" in rest or "--help" in rest:
        print(f"recipes: {', '.join(recipes)} (default {recipes[0]}; pick one with --recipe NAME)")
    return main(["recipe", picked.recipe, *rest])


def run(args: argparse.Namespace) -> int:
    from bearingrl.recipe import RECIPES, STAGES, RecipeRun, load_recipe, run_recipe

    if args.list:
        for path in sorted(RECIPES.glob("*.yaml")):
            recipe = load_recipe(str(path))
            print(
                f"{recipe.name}: {recipe.algorithm} {recipe.config}, seeds {list(recipe.seeds)}; {recipe.description}"
            )
        return 0
    if not args.recipe:
        raise UsageError("recipe", "name a recipe (bearingrl recipe --list)")
    try:
        recipe = load_recipe(args.recipe)
    except ValueError as err:
        raise UsageError("recipe", str(err)) from None
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    if not stages or any(s not in STAGES for s in stages):
        raise UsageError("--stages", f"must be some of {list(STAGES)}, got {args.stages!r}")
    from bearingrl.config import parse_overrides

    try:
        eval_env = parse_overrides(args.eval_set)
    except ValueError as err:
        raise UsageError("--eval-set", str(err)) from None
    for item in args.train_set:
        if "=" not in item:
            raise UsageError("--train-set", f"must look like key=value, got {item!r}")
    out = writable_folder(args.out or str(Path("runs") / "recipes" / recipe.name), "--out")
    changes = {"episodes": args.episodes, "chunk_size": args.chunk_size}
    recipe_run = RecipeRun(recipe, out, args.workers, tuple(args.train_set), changes, eval_env)
    if args.dry_run:
        from bearingrl.recipe import plan

        print(f"recipe {recipe.name}: {recipe.description}")
        print("\n".join(plan(recipe_run, stages)))
        return 0
    from bearingrl.files import FolderBusyError
    from bearingrl.processes import Terminated, terminate_raises

    try:
        with terminate_raises():  # SIGTERM stops the seeds in training (each saves a checkpoint) first
            choice = run_recipe(recipe_run, [s for s in STAGES if s in stages], command_line(args))
    except (ValueError, RuntimeError, FolderBusyError) as err:  # busy: another compare writes a stage's folder
        print(f"bearingrl recipe: {err}")
        return 1
    except Terminated:
        print(f"bearingrl recipe: stopped by SIGTERM; the same command continues from {out}", file=sys.stderr)
        return 143
    if choice:
        print(f"chosen: seed {choice['chosen_seed']} ({choice['chosen_policy']})")
    print(f"recipe report: {out / 'recipe.md'}")
    return 0
