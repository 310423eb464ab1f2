"""``bearingrl expert-iteration``: the tree improves a policy-and-value network, the network guides the tree.

Each round searches ``--num-envs`` fresh episodes of the world of ``--eval-set`` (default
``v2val_front_back``) with the batched tree (from the second round guided by the last network:
its logits rank the nodes' actions, or greedy's do with ``--greedy-ranks``; its value ends a
simulation at the tree's edge, or after the rollout with ``--net-leaf tail``; ``--root gumbel``
for Gumbel search at the root), fits the network on the search's targets and on the returns that
followed, and scores greedy, the network alone and the tree with it on the first
``--val-episodes`` episodes of the set. With ``--address`` the searches run on a Ray cluster.
The run folder (``RUN_DIR/NAME``) gets ``net_r{k}.pt`` per round and ``net.pt`` (policy specs
``pvnet:file=.../net.pt`` and ``mcts:...:net=.../net.pt``), ``rounds.csv`` (the curve) and
``exit_state.pt``, all rewritten atomically after every round; a killed run continues with
``--resume`` from its last finished round, with the same numbers.
Example: ``bearingrl expert-iteration --name fb_exit --rounds 5``.
"""

from __future__ import annotations

import argparse
import sys

from bearingrl.cli.common import UsageError, describe, positive_int

# ExItConfig fields set by a flag of the same name: (field, type, help)
SETTING_FLAGS = (
    ("rounds", positive_int, "rounds"),
    ("num_envs", positive_int, "episodes per round"),
    ("iterations", positive_int, "tree simulations per decision"),
    ("depth", positive_int, "tree depth"),
    ("particles", positive_int, "particles per tree node"),
    ("discount", float, "the tree's and the value's discount"),
    ("tau", float, "temperature of the policy target's softmax of scaled Q"),
    ("replay_rounds", positive_int, "rounds of targets each fit reads"),
    ("epochs", positive_int, "passes per fit"),
    ("lr", float, "Adam's learning rate"),
    ("val_episodes", int, "validation episodes per round, 0 for none"),
    ("chunk_envs", int, "episodes per search task, 0 for one batch of --num-envs"),
    ("search_repeats", positive_int, "independent searches pooled at every step"),
    ("particle_width", int, "width of the network's pooled particle encoder, 0 for the belief summary alone"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bearingrl.expert_iteration import ExItConfig

    d = ExItConfig()
    parser.description = describe(__doc__)
    parser.add_argument(
        "--eval-set", default=d.eval_set, help=f"the validation set and its world (default: {d.eval_set})"
    )
    for flag, kind, what in SETTING_FLAGS:
        default = getattr(d, flag)
        parser.add_argument(
            "--" + flag.replace("_", "-"), type=kind, default=default, help=f"{what} (default: {default})"
        )
    parser.add_argument("--no-shield", action="store_true", help="search and validate without the safety shield")
    parser.add_argument(
        "--greedy-ranks", action="store_true", help="the tree ranks its actions by greedy's estimate, not the network's"
    )
    parser.add_argument(
        "--root", choices=("uct", "gumbel"), default=d.root, help="the tree's root: UCT or Gumbel search (default: uct)"
    )
    parser.add_argument("--considered", type=positive_int, default=d.considered, help="the Gumbel root's candidates")
    parser.add_argument(
        "--net-leaf",
        choices=("edge", "tail"),
        default=d.net_leaf,
        help="where the network's value ends a simulation: at the tree's edge, or after the rollout (default: edge)",
    )
    parser.add_argument("--seed", type=int, default=d.seed, help="seed of the episodes, the tree and the fits")
    parser.add_argument("--name", required=True, help="the run folder's name (RUN_DIR/NAME)")
    parser.add_argument("--run-dir", default="runs", help="where run folders go (default: runs)")
    parser.add_argument("--resume", action="store_true", help="continue the run NAME from its last finished round")
    parser.add_argument(
        "--address",
        default=None,
        help="run the searches' chunks (--chunk-envs) as tasks of the Ray cluster at this address; the same "
        "numbers as here (default: no cluster)",
    )
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bearingrl.cli.common import set_threads, writable_folder
    from bearingrl.expert_iteration import ExItConfig, ExpertIteration
    from bearingrl.training.config import RUN_NAME_RULE, is_run_name

    try:
        settings = ExItConfig(
            eval_set=args.eval_set, shield=not args.no_shield, net_prior=not args.greedy_ranks, net_leaf=args.net_leaf,
            root=args.root, considered=args.considered, seed=args.seed,
            **{field: getattr(args, field) for field, _, _ in SETTING_FLAGS},
        )  # fmt: skip
    except ValueError as err:
        flag = "--" + str(err).split(".", 1)[1].split(" ", 1)[0].replace("_", "-")
        raise UsageError(flag, str(err)) from None
    if not is_run_name(args.name):
        raise UsageError("--name", f"must be {RUN_NAME_RULE.removeprefix('null or ')}, got {args.name!r}")
    writable_folder(Path(args.run_dir), "--run-dir")
    set_threads(args.threads)
    try:
        loop = ExpertIteration(settings, Path(args.run_dir) / args.name, resume=args.resume, address=args.address)
    except (ValueError, FileNotFoundError) as err:
        print(f"bearingrl expert-iteration: {err}", file=sys.stderr)
        return 2
    from bearingrl.files import FolderBusyError

    try:
        net = loop.run(log=lambda line: print(line, flush=True))
    except (ValueError, FolderBusyError) as err:
        print(f"bearingrl expert-iteration: {err}", file=sys.stderr)
        return 2
    print(f"wrote {net} (rounds: {loop.run_dir / 'rounds.csv'}; policies: pvnet:file={net}, mcts:...:net={net})")
    return 0
