"""``bearingrl demo`` (what ``make demo`` runs): compare the planners and the shipped learners.

Evaluates the random and greedy planners, the tree planner (``mcts``, its best setting on the
default world) and the policies shipped in ``bearingrl/data/policies`` (read as
``pretrained:<name>``, docs/results.md says how each was trained) on the same 32 seeded
episodes of the default world (evaluation set v1, a smaller sample), writes the table and
figures, renders one greedy episode as a GIF, and prints where everything is. About a minute on
one core of a small machine.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bearingrl.cli.common import add_threads_argument, describe, set_threads

# the baselines the learners are shown against: random, greedy (K = 4) and the tree planner
PLANNERS = ("random", "greedy", "mcts:iterations=10:depth=3")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument("--out", default="results/demo", help="output folder (default: results/demo)")
    parser.add_argument("--episodes", type=int, default=32, help="episodes per policy (default: 32)")
    parser.add_argument(
        "--policies",
        default=None,
        help=f"policy specs (default: {','.join(PLANNERS)} and every shipped policy as pretrained:<name>)",
    )
    parser.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    add_threads_argument(parser)


def run(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from bearingrl.evaluation.compare import run_comparison
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.evaluation.policy_spec import parse_policy_list

    if args.policies is None:
        args.policies = ",".join([*PLANNERS, *(f"pretrained:{name}" for name in shipped_policies())])
    out = Path(args.out)
    eval_set = load_eval_set("v1").with_overrides(episodes=args.episodes, chunk_size=args.episodes)
    print(
        f"Comparing {args.policies} on {eval_set.episodes} episodes of the default world "
        f"(200 m, {eval_set.env.n_particles} particles, {eval_set.env.horizon} steps), "
        "the same episodes for every policy."
    )
    comparison = run_comparison(
        parse_policy_list(args.policies),
        eval_set,
        out,
        latency_batches=(1, 64),
        command=f"bearingrl demo --out {args.out} --episodes {args.episodes}",
    )
    table = comparison.files.get("table.md")
    if table is not None:
        print()
        print(Path(table).read_text().split("\n\n", 3)[-1].split("## ")[0].strip())
        print()
    if not args.no_gif and not comparison.failures:
        from bearingrl.evaluation.episode_plot import render_gif
        from bearingrl.evaluation.evaluator import record_episode

        episode = record_episode("greedy", eval_set.env, seed=0)
        comparison.files["greedy_episode.gif"] = render_gif(episode, out / "greedy_episode.gif", every=2)
    print(f"table:   {table}  (CSV: {comparison.files.get('table.csv')})")
    for name, path in comparison.files.items():
        if name.endswith((".png", ".gif")):
            print(f"figure:  {path}")
    print(
        "Next: `bearingrl compare --eval-set suite-v2-val --worlds default --workers 2 "
        "--policies greedy,pretrained:sac_entropy_shield_avg5 --out results/val` (1,000 validation "
        "episodes, the set to make choices on, about a minute on 2 cores; docs/evaluation.md)"
    )
    return 1 if comparison.failures else 0


def shipped_policies() -> list[str]:
    """Names of the policies in ``bearingrl/data/policies`` (``pretrained:<name>`` specs): the
    discrete SAC for the bearing sensor (ahead of greedy on three test sets, docs/results.md)
    first, then the others by name."""
    from bearingrl.training.policy_io import pretrained_names

    return sorted(pretrained_names(), key=lambda name: (name != "sac_entropy_shield_avg5", name))
