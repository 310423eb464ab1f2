"""A shipped recipe, end to end: train every seed, choose on validation, score every seed on test.

A recipe (``bearingrl/configs/recipes/NAME.yaml``, or a YAML path) names a training config and
its seeds, where it claims to work (``worlds``), the validation and test suites, and the
reference. ``bearingrl recipe NAME`` then runs, in ``OUT`` (default ``runs/recipes/NAME``):

1. **train**: ``bearingrl train ALGORITHM --config CONFIG seed=S`` for every seed, ``workers``
   at a time, each in its own process (``OUT/seeds/sS``; a killed seed resumes from its last
   checkpoint), then ``bearingrl export --average K`` (``OUT/seeds/sS/policy_avg{K}.pt``);
2. **validate**: every seed as one seed group against the reference on the validation suite's
   worlds (``OUT/validation``);
3. **choose** (``choose_seed``): among the seeds whose near-collision steps are no worse than the
   reference's in every world (one-sided 95 % bound below the margin, docs/evaluation.md), the
   one with the smallest sum over the worlds of its mean-error difference; written to
   ``OUT/choice.json`` with the rule and every seed's numbers;
4. **test**: every seed again as one seed group on the test suite (``OUT/test``), scored once:
   the algorithm-level result and the chosen network's row are both there.

``OUT/recipe.md`` puts the choice and both suites' seed-group tables together. Each stage is
kept on disk, so running the same command again continues where it stopped (finished seeds are
not retrained, finished evaluation chunks are not rerun).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bearingrl.files import atomic_write_text
from bearingrl.processes import die_with_parent
from bearingrl.yamlio import load_yaml

RECIPES = Path(__file__).resolve().parent / "configs" / "recipes"
STAGES = ("train", "validate", "test")
GROUP = "recipe"  # the seed group's label in the recipe's reports


@dataclass(frozen=True)
class Recipe:
    """What a recipe file holds (module docstring)."""

    name: str
    algorithm: str
    config: str
    seeds: tuple[int, ...]
    worlds: tuple[str, ...]
    average: int = 5
    validation: str = "suite-v2-val"
    test: str = "suite-v2"
    reference: str = "greedy"
    overrides: tuple[str, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        from bearingrl.algorithms.registry import ALGORITHMS
        from bearingrl.evaluation.suite import SUITES

        SUITE_NAMES = tuple(SUITES)

        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"recipe {self.name}: algorithm must be one of {list(ALGORITHMS)}, got {self.algorithm!r}")
        if len(self.seeds) < 2 or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"recipe {self.name}: seeds must be two or more distinct integers, got {list(self.seeds)}")
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            raise ValueError(f"recipe {self.name}: seeds must be integers >= 0, got {list(self.seeds)}")
        if not self.worlds:
            raise ValueError(f"recipe {self.name}: worlds must name at least one world")
        if not isinstance(self.average, int) or isinstance(self.average, bool) or not 1 <= self.average <= 20:
            raise ValueError(f"recipe {self.name}: average must be an integer in [1, 20], got {self.average!r}")
        for key in ("validation", "test"):
            if getattr(self, key) not in SUITE_NAMES:
                raise ValueError(
                    f"recipe {self.name}: {key} must be one of {list(SUITE_NAMES)}, got {getattr(self, key)!r}"
                )


def load_recipe(name_or_path: str) -> Recipe:
    """A shipped recipe by name, or a recipe YAML file; ``ValueError`` naming what is wrong."""
    path = Path(name_or_path)
    if not path.suffix:
        path = RECIPES / f"{name_or_path}.yaml"
    if not path.is_file():
        shipped = sorted(p.stem for p in RECIPES.glob("*.yaml"))
        raise ValueError(f"no recipe {name_or_path!r}; shipped recipes: {shipped}")
    data = load_yaml(path.read_text(encoding="utf-8")) or {}
    known = set(Recipe.__dataclass_fields__)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown}; a recipe has {sorted(known)}")
    for key in ("seeds", "worlds", "overrides"):
        if key in data:
            data[key] = tuple(data[key])
    data.setdefault("name", path.stem)
    try:
        return Recipe(**data)
    except TypeError as err:
        raise ValueError(f"{path}: {err}") from None


@dataclass
class RecipeRun:
    """Where a recipe's stages write, and the options of this run."""

    recipe: Recipe
    out: Path
    workers: int = 1  # seeds trained at once, and evaluation worker processes
    train_overrides: tuple[str, ...] = ()
    eval_changes: dict[str, Any] = field(default_factory=dict)  # episodes, chunk_size for the suites
    eval_env: dict[str, Any] = field(default_factory=dict)  # EnvConfig overrides of the evaluation worlds
    log: Callable[[str], None] = print
    figures: bool = True  # the suites' figures (profiles.png among them)
    latency_batches: tuple[int, ...] = (1,)  # decision latency measured at these batch sizes

    def seed_dir(self, seed: int) -> Path:
        return self.out / "seeds" / f"s{seed}"

    def policy_file(self, seed: int) -> Path:
        return self.seed_dir(seed) / f"policy_avg{self.recipe.average}.pt"

    def members(self) -> list[str]:
        return [str(self.policy_file(s)) for s in self.recipe.seeds]


def _train_command(run: RecipeRun, seed: int) -> list[str]:
    r = run.recipe
    base = [sys.executable, "-m", "bearingrl.cli", "train", r.algorithm]
    folder = run.seed_dir(seed)
    if (folder / "checkpoints").is_dir() and any((folder / "checkpoints").glob("ckpt_*.pt")):
        return base + ["--resume", str(folder)]
    return base + [
        "--config", r.config, f"seed={seed}", f"name=s{seed}", f"run_dir={folder.parent}",
        "logger.progress_bar=false", *r.overrides, *run.train_overrides,
    ]  # fmt: skip


def train_seeds(run: RecipeRun) -> None:
    """Train (or resume) every seed without its exported policy, ``run.workers`` processes at a
    time, then export each. ``RuntimeError`` naming the seed and its log when one fails; the
    processes still running are stopped with it (SIGTERM: each saves a checkpoint first), and so
    they are when this process ends any other way (``bearingrl.processes``)."""
    todo = [s for s in run.recipe.seeds if not run.policy_file(s).is_file()]
    pending, running = list(todo), {}
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    (run.out / "seeds").mkdir(parents=True, exist_ok=True)
    try:
        while pending or running:
            while pending and len(running) < run.workers:
                seed = pending.pop(0)
                log_path = run.out / "seeds" / f"s{seed}.log"
                run.log(f"recipe {run.recipe.name}: training seed {seed} (log: {log_path})")
                with open(log_path, "a", encoding="utf-8") as fh:
                    running[seed] = subprocess.Popen(_train_command(run, seed), stdout=fh, stderr=subprocess.STDOUT,
                                                     env=env, preexec_fn=die_with_parent)  # fmt: skip
            time.sleep(0.5)
            for seed, proc in list(running.items()):
                if proc.poll() is None:
                    continue
                del running[seed]
                if proc.returncode != 0:
                    raise RuntimeError(
                        f"recipe {run.recipe.name}: seed {seed} stopped with status {proc.returncode}; see "
                        f"{run.out / 'seeds' / f's{seed}.log'} (the same command resumes it)"
                    )
                _export(run, seed)
    finally:
        for proc in running.values():
            proc.terminate()
        for proc in running.values():
            proc.wait()


def _export(run: RecipeRun, seed: int) -> None:
    """``bearingrl export SEED_DIR POLICY --average K``: the mean of the seed's last K checkpoints,
    read back before it counts as exported."""
    from bearingrl.training.policy_io import export_loadable_policy

    out = run.policy_file(seed)
    try:
        export_loadable_policy(run.seed_dir(seed), out, force=True, average=run.recipe.average)
    except (FileNotFoundError, ValueError) as err:
        raise RuntimeError(f"recipe {run.recipe.name}: exporting seed {seed} failed ({err})") from None
    run.log(f"recipe {run.recipe.name}: seed {seed} exported to {out}")


def evaluate_group(run: RecipeRun, suite: str, folder: str, command: str | None = None):
    """Every seed as one seed group against the reference on ``suite``'s recipe worlds."""
    from bearingrl.evaluation.eval_set import world_name
    from bearingrl.evaluation.seed_groups import SeedGroup
    from bearingrl.evaluation.suite import load_suite, run_suite

    sets = [s for s in load_suite(run.eval_env, suite, **run.eval_changes) if world_name(s.name) in run.recipe.worlds]
    if len(sets) != len(run.recipe.worlds):
        raise ValueError(f"recipe {run.recipe.name}: worlds {list(run.recipe.worlds)} are not all in {suite}")
    group = SeedGroup(GROUP, tuple(run.members()))
    specs = [run.recipe.reference, *group.members]
    return run_suite(specs, sets, run.out / folder, groups=[group], reference=run.recipe.reference,
                     latency_batches=run.latency_batches, figures=run.figures, progress=False, command=command,
                     workers=run.workers, log=run.log)  # fmt: skip


def choose_seed(run: RecipeRun, suite_result) -> dict[str, Any]:
    """The choice rule (module docstring) on the validation suite's seed groups."""
    from bearingrl.stats.power import NON_INFERIORITY_MARGINS, non_inferiority_bound

    margin = NON_INFERIORITY_MARGINS["d_near_collision_steps"]
    seeds = {}
    for seed, member in zip(run.recipe.seeds, run.members()):
        worlds = {}
        for scenario, comparison in suite_result.comparisons.items():
            stats = next(g for g in comparison.groups if g.label == GROUP)
            tests = stats.per_seed[member]
            near = tests["d_near_collision_steps"]
            bound = non_inferiority_bound(near.value, near.se, near.n)
            worlds[scenario] = {"d_mean_error": tests["d_mean_error"].value, "near_collision_bound": bound}
        total = sum(w["d_mean_error"] for w in worlds.values())
        safe = all(
            math.isfinite(w["near_collision_bound"]) and w["near_collision_bound"] < margin for w in worlds.values()
        )
        seeds[seed] = {"policy": member, "sum_d_mean_error": total, "near_collisions_no_worse": safe, "worlds": worlds}
    eligible = [s for s, v in seeds.items() if v["near_collisions_no_worse"]]
    pool = eligible or list(seeds)
    chosen = min(pool, key=lambda s: seeds[s]["sum_d_mean_error"])
    return {
        "rule": (
            "among the seeds whose near-collision steps are no worse than the reference in every world (one-sided "
            f"95 % bound below +{100 * margin:.2f} pp), the smallest sum over the worlds of the mean-error difference"
        ),
        "chosen_seed": chosen,
        "chosen_policy": seeds[chosen]["policy"],
        "no_seed_passed_the_safety_rule": not eligible,
        "seeds": seeds,
    }


def run_recipe(run: RecipeRun, stages: Sequence[str] = STAGES, command: str | None = None) -> dict[str, Any]:
    """Run ``stages`` (in order) of the recipe; returns the choice (``OUT/choice.json``)."""
    run.out.mkdir(parents=True, exist_ok=True)
    choice: dict[str, Any] = {}
    if "train" in stages:
        train_seeds(run)
    missing = [str(run.policy_file(s)) for s in run.recipe.seeds if not run.policy_file(s).is_file()]
    if missing and ("validate" in stages or "test" in stages):
        raise ValueError(f"recipe {run.recipe.name}: not trained yet ({', '.join(missing)}); run its train stage")
    if "validate" in stages:
        run.log(f"recipe {run.recipe.name}: every seed on {run.recipe.validation} ({', '.join(run.recipe.worlds)})")
        validation = evaluate_group(run, run.recipe.validation, "validation", command)
        choice = choose_seed(run, validation)
        atomic_write_text(run.out / "choice.json", json.dumps(choice, indent=1) + "\n")
        run.log(f"recipe {run.recipe.name}: chose seed {choice['chosen_seed']} ({choice['chosen_policy']})")
    if "test" in stages:
        if not (run.out / "choice.json").is_file():
            raise ValueError(f"recipe {run.recipe.name}: no choice yet ({run.out / 'choice.json'}); validate first")
        choice = json.loads((run.out / "choice.json").read_text(encoding="utf-8"))
        run.log(f"recipe {run.recipe.name}: every seed on {run.recipe.test}, scored once")
        evaluate_group(run, run.recipe.test, "test", command)
    atomic_write_text(run.out / "recipe.md", recipe_markdown(run, choice))
    return choice


def plan(run: RecipeRun, stages: Sequence[str] = STAGES) -> list[str]:
    """What ``run_recipe`` would do for ``stages``, one line a step, as commands a user can run
    (``bearingrl recipe NAME --dry-run`` prints it); the steps already done say so."""
    import shlex

    r, lines = run.recipe, []
    if "train" in stages:
        for seed in r.seeds:
            if run.policy_file(seed).is_file():
                lines.append(f"train seed {seed}: done ({run.policy_file(seed)})")
                continue
            command = ["bearingrl", *_train_command(run, seed)[3:]]
            lines.append(f"train seed {seed}: {shlex.join(command)}")
            lines.append(f"  then: bearingrl export {run.seed_dir(seed)} {run.policy_file(seed)} --average {r.average}")
    seeds = ",".join(str(seed) for seed in r.seeds)
    members = shlex.quote(f"{GROUP}={run.out / 'seeds'}/s{{{seeds}}}/policy_avg{r.average}.pt")
    worlds = ",".join(r.worlds)
    for stage, suite in (("validate", r.validation), ("test", r.test)):
        if stage in stages:
            folder = run.out / ("validation" if stage == "validate" else "test")
            lines.append(
                f"{stage}: every seed as one group against {r.reference} on {suite} ({worlds}): "
                f"bearingrl compare --eval-set {suite} --worlds {worlds} --policies {r.reference} "
                f"--group {members} --reference {r.reference} --out {folder}"
            )
            if stage == "validate":
                lines.append(f"  then: choose a seed ({run.out / 'choice.json'}), the rule in bearingrl/recipe.py")
    return lines


def recipe_markdown(run: RecipeRun, choice: dict[str, Any]) -> str:
    """``OUT/recipe.md``: the recipe, the choice and the stages' summaries that exist."""
    r = run.recipe
    lines = [f"# Recipe {r.name}", "", r.description or "", "",
             f"- training: `bearingrl train {r.algorithm} --config {r.config} seed=S` for S in {list(r.seeds)}"
             + (f" with {' '.join(r.overrides + run.train_overrides)}" if r.overrides or run.train_overrides else ""),
             f"- policy per seed: the mean of its last {r.average} checkpoints' weights",
             f"- worlds: {', '.join(r.worlds)}; reference: `{r.reference}`",
             f"- validation: {r.validation}; test: {r.test}", ""]  # fmt: skip
    if choice:
        lines += [f"**Chosen on validation: seed {choice['chosen_seed']}** (`{choice['chosen_policy']}`). "
                  f"Rule: {choice['rule']}.", ""]  # fmt: skip
        if choice.get("no_seed_passed_the_safety_rule"):
            lines += ["No seed passed the safety rule; the choice is the smallest sum among all seeds.", ""]
    from bearingrl.evaluation.tables import SuiteFiles, group_table

    for stage, suite in (("validation", r.validation), ("test", r.test)):
        folder = run.out / stage
        if not (folder / "seed_groups_summary.csv").is_file():
            continue
        chosen = choice.get("chosen_policy")
        lines += [f"## {stage} ({suite})", "", group_table(SuiteFiles.read(folder), GROUP, chosen),
                  f"Every table of this stage: `{folder / 'summary.md'}`.", ""]  # fmt: skip
    return "\n".join(lines) + "\n"


__all__ = ["GROUP", "RECIPES", "STAGES", "Recipe", "RecipeRun", "choose_seed", "load_recipe", "plan", "run_recipe"]
