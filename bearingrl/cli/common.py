"""What several ``bearingrl`` sub-commands share, declared once.

The lazily loaded sub-command parser, the help description taken from a docstring, the
evaluation-set options (``--eval-set``, ``--episodes``, ``--seed``, ``--chunk-size``,
``--set``), ``--threads``, ``--latency-batches`` and the command line recorded in result files.
Nothing heavy is imported at module level: ``bearingrl --help`` imports this module.
"""

from __future__ import annotations

import argparse
import importlib
import math
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bearingrl.evaluation.eval_set import EvalSet


class UsageError(Exception):
    """A bad command-line argument found before any work: ``bearingrl.cli.main`` prints
    ``bearingrl <command>: error: argument <flag>: <message>`` (one line, on stderr) and returns 2."""

    def __init__(self, flag: str, message: str) -> None:
        super().__init__(f"argument {flag}: {message}")
        self.flag = flag


class LazyParser(argparse.ArgumentParser):
    """A sub-command parser whose options come from ``module.add_arguments(parser)``, called
    the first time the parser is used (parsed or asked for help), so that a command's module,
    and torch behind it, is imported only when that command runs."""

    def __init__(self, *args, module: str | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._arguments_from = module

    def _add_module_arguments(self) -> None:
        module, self._arguments_from = self._arguments_from, None
        if module is not None:
            importlib.import_module(module).add_arguments(self)

    def parse_known_args(self, args=None, namespace=None):
        self._add_module_arguments()
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:
        self._add_module_arguments()
        return super().format_usage()

    def format_help(self) -> str:
        self._add_module_arguments()
        return super().format_help()

    def error(self, message: str):
        """One line naming the argument (not argparse's usage block), exit status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def describe(doc: str | None) -> str:
    """The first line of a docstring as a ``--help`` description, without reST's double backticks."""
    lines = (doc or "").strip().splitlines()
    return lines[0].replace("``", "") if lines else ""


# ----------------------------------------------------------------------------- options


def positive_ints(text: str) -> list[int]:
    """``"1,64"`` -> ``[1, 64]``; ``""`` -> ``[]``. An ``argparse`` type: anything else is a usage error."""
    try:
        values = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}") from None
    if any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers (>= 1), got {text!r}")
    return values


SEED_MAX = 2**63 - 1  # torch.Generator.manual_seed and numpy's SeedSequence both take it


def _integer(text: str, low: int, high: int | None, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low or (high is not None and value > high):
        allowed = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
        raise argparse.ArgumentTypeError(f"{what} must be {allowed}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An ``argparse`` type: an integer >= 1."""
    return _integer(text, 1, None, "the value")


def nonnegative_int(text: str) -> int:
    """An ``argparse`` type: an integer >= 0."""
    return _integer(text, 0, None, "the value")


def seconds(text: str) -> float:
    """An ``argparse`` type: a finite number of seconds in [0, 3600] (0: one call is enough)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0.0 <= value <= 3600.0):  # also false for nan
        raise argparse.ArgumentTypeError(f"must be a number of seconds in [0, 3600], got {text!r}")
    return value


def seed_int(text: str) -> int:
    """An ``argparse`` type: a seed, an integer in ``[0, 2^63 - 1]``."""
    return _integer(text, 0, SEED_MAX, "a seed")


LATENCY_BATCH_MAX = 4096  # a latency batch holds B beliefs at once: 4096 x 10,000 particles is 0.6 GB


def latency_batches(text: str) -> list[int]:
    """An ``argparse`` type: ``positive_ints``, each at most ``LATENCY_BATCH_MAX``."""
    values = positive_ints(text)
    if any(v > LATENCY_BATCH_MAX for v in values):
        raise argparse.ArgumentTypeError(f"each batch size must be in [1, {LATENCY_BATCH_MAX}], got {text!r}")
    return values


def add_latency_batches_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--latency-batches",
        type=latency_batches,
        default=[1, 64],
        metavar="B,B",
        help="batch sizes for the decision-latency measurement; '' to skip (default: 1,64)",
    )


def add_set_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--set FIELD=VALUE`` (repeatable) -> ``args.env_overrides``, a list of strings."""
    parser.add_argument(
        "--set",
        dest="env_overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change an EnvConfig field of the scenario, e.g. --set sigma_deg=3 (repeatable)",
    )


def add_threads_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads", type=positive_int, default=1, help="torch threads (default: 1; fastest on small shared CPUs)"
    )


# what evaluate and compare run without --eval-set: a validation set (choices are made there), so a
# test set is only ever scored by asking for it
DEFAULT_EVAL_SET = "v2val_default"


def add_eval_set_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``evaluation set`` option group of ``evaluate`` and ``compare``, and ``--threads``."""
    g = parser.add_argument_group("evaluation set")
    g.add_argument(
        "--eval-set",
        default=DEFAULT_EVAL_SET,
        help="packaged set name (bearingrl/data/eval_set_NAME.yaml: v2val_default, v2val_noisy, v2val_fast, "
        "v2val_front_back are suite v2's validation sets, to choose on; v2_<world> its test sets, to score a "
        "frozen policy once; v1, noisy, fast, front_back the older small sets), a YAML path, or, for compare, "
        "suite-v2-val (every validation set), suite-v2 (every test set), suite-v2b or suite-v2c (a second and "
        "a third front_back test set), suite-v2-hw-val or suite-v2-hw (the antenna and two-emitter worlds' "
        "validation and test sets), suite (the v1-era sets) (default: v2val_default, 1,000 episodes of the "
        "default world; a test set is only ever run by its name)",
    )
    g.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="number of episodes (default: the set's, 1,000 for v2val_default)",
    )
    g.add_argument("--seed", type=seed_int, default=None, help="base seed of the episodes (default: the set's)")
    g.add_argument(
        "--chunk-size",
        type=positive_int,
        default=None,
        help="episodes per batched env (default: the set's, 250 for v2val_default)",
    )
    add_set_argument(g)
    add_threads_argument(parser)


# ----------------------------------------------------------------------------- reading them


def scenario_from_args(args: argparse.Namespace) -> EvalSet:
    """The evaluation set named by ``--eval-set`` with the ``--set`` changes to its world;
    ``UsageError`` naming the flag for an unknown or broken set or a bad change."""
    from bearingrl.config import parse_overrides
    from bearingrl.evaluation.eval_set import load_eval_set

    try:
        load_eval_set(args.eval_set)
    except (ValueError, OSError) as err:
        raise UsageError("--eval-set", str(err)) from None
    try:
        return load_eval_set(args.eval_set, parse_overrides(args.env_overrides))
    except ValueError as err:
        raise UsageError("--set", str(err)) from None


def eval_set_from_args(args: argparse.Namespace) -> EvalSet:
    """``scenario_from_args`` with ``--episodes``, ``--seed`` and ``--chunk-size`` applied, and
    its records checked against the machine's memory (``check_records_fit``)."""
    base = scenario_from_args(args)
    try:
        eval_set = base.with_overrides(episodes=args.episodes, seed=args.seed, chunk_size=args.chunk_size)
    except ValueError as err:  # argparse checked each one; the set's own checks have the last word
        raise UsageError("--episodes/--seed/--chunk-size", str(err)) from None
    check_records_fit([eval_set])
    check_beliefs_fit([eval_set])
    return eval_set


# Per-step records an evaluation keeps per episode and step: six float32/bool fields, and the
# float64 metrics computed from them (a generous 64 bytes).
RECORD_BYTES_PER_STEP = 64


def _check_half_memory(need: int, flag: str, subject: str, of: str, hint: str = "") -> None:
    """``UsageError`` naming ``flag`` when ``need`` bytes (``subject`` needs them, ``of`` what)
    exceed half this machine's memory; nothing where the OS does not say its memory."""
    from bearingrl.files import physical_memory_bytes

    memory = physical_memory_bytes()
    if memory is not None and need > memory // 2:
        message = f"{subject} need about {need / 2**30:.1f} GiB of {of}; this machine has {memory / 2**30:.1f} GiB"
        raise UsageError(flag, f"{message} (use at most half of it){hint}")


def check_records_fit(eval_sets) -> None:
    """``UsageError`` naming ``--episodes`` when one policy's per-step records of the largest
    set would not fit in half this machine's memory (checked before the output folder is made)."""
    need = max(s.episodes * s.env.horizon * RECORD_BYTES_PER_STEP for s in eval_sets)
    episodes = max(s.episodes for s in eval_sets)
    _check_half_memory(need, "--episodes", f"{episodes:,} episodes", "per-step records per policy")


# Memory per particle of one chunk's batched beliefs with the filter's and the planner's
# temporaries: peak RSS of `evaluate --policy greedy:K=1`, 50 envs, 20,000 against 200,000
# particles each, differed by 1.22 GB over 9 million particles (AMD EPYC, torch 2.14).
BELIEF_BYTES_PER_PARTICLE = 140


def check_beliefs_fit(eval_sets) -> None:
    """``UsageError`` naming ``--set`` when one chunk's batched beliefs (``chunk_size`` envs of
    ``n_particles`` each) would not fit in half this machine's memory (before any work)."""
    worst = max(eval_sets, key=lambda s: min(s.chunk_size, s.episodes) * s.env.n_particles)
    envs = min(worst.chunk_size, worst.episodes)
    need = envs * worst.env.n_particles * BELIEF_BYTES_PER_PARTICLE
    subject = f"n_particles={worst.env.n_particles:,} in chunks of {envs} envs"
    _check_half_memory(need, "--set", subject, "beliefs", ": lower n_particles or --chunk-size")


def writable_folder(path: str | Path, flag: str) -> Path:
    """Create the output folder ``path`` (and its parents) and prove a file can be written in
    it, before any work; ``UsageError`` naming ``flag`` otherwise (a file in the way, no
    permission, a read-only or special file system)."""
    import tempfile

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(flag, f"{str(path)!r} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as err:
        raise UsageError(flag, f"cannot write into {str(path)!r} ({err.strerror or err})") from None
    return path


def writable_file(path: str | Path, flag: str, suffixes: tuple[str, ...] = ()) -> Path:
    """An output file path whose folder can be written (created if needed) and, when
    ``suffixes`` are given, whose extension is one of them; ``UsageError`` naming ``flag``."""
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(flag, f"must be a file name ending in {' or '.join(suffixes)}, got {str(path)!r}")
    if path.is_dir():
        raise UsageError(flag, f"{str(path)!r} is a folder, not a file")
    writable_folder(path.parent, flag)
    return path


def policies_from_args(text: str, flag: str, env_config, single: bool = False) -> list:
    """Parse and prepare every comma-separated policy spec in ``text`` (planners built,
    checkpoints loaded) before any episode runs: the ``PreparedPolicy`` list, or
    ``UsageError`` naming ``flag`` and the bad spec; ``single``: exactly one spec."""
    from bearingrl.evaluation.policy_spec import PolicyError, parse_policy_list, prepare_policy

    try:
        specs = parse_policy_list(text)
        if single and len(specs) != 1:
            raise ValueError(f"one policy spec (bearingrl compare takes several), got {text!r}")
        return [prepare_policy(spec, env_config) for spec in specs]
    except (ValueError, PolicyError) as err:
        raise UsageError(flag, str(err)) from None


def command_line(args: argparse.Namespace | None = None) -> str:
    """The command as typed (for the record in result files): the arguments ``bearingrl.cli.main``
    parsed, or ``sys.argv`` when there are none."""
    argv = getattr(args, "_argv", None)
    return "bearingrl " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))


def set_threads(n: int) -> None:
    import torch

    torch.set_num_threads(max(1, int(n)))
