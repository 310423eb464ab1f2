"""A continuous-action learner from Python: the continuous SAC with the shield it learns through
(``csac_entropy_shield_project``), trained, exported as the mean of its last checkpoints, and
scored against greedy on the same validation episodes, with how often the shield chose the action.

    python examples/continuous_sac.py                       # the config's 153,600 frames: ~10 CPU minutes
    python examples/continuous_sac.py --frames 4096 --episodes 4   # a smoke run (what the tests do)

The action is a velocity command in [-1, 1]^2 (scaled into the unit disc times the seeker's
speed). The shield (``task.shield.mode: project``) replaces an unsafe velocity by the nearest
safe heading before the env steps, writes its safe headings into every observation, and the
critics value every action through its projection onto that safe set, so the actor is never
credited for an action the shield would replace (docs/training.md, "Training with the shield").
``shield replaced`` is the share of steps at which the shield, not the policy, chose the action.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None, help="training frames (default: the config's)")
    parser.add_argument("--episodes", type=int, default=200, help="validation episodes (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from bearingrl.evaluation import evaluate, load_eval_set
    from bearingrl.stats.metrics import paired_difference
    from bearingrl.training.config import load_train_config
    from bearingrl.training.policy_io import export_loadable_policy
    from bearingrl.training.trainer import OffPolicyTrainer

    with tempfile.TemporaryDirectory() as runs:
        overrides = [f"seed={args.seed}", f"run_dir={runs}", "name=csac", "logger.wandb_mode=disabled",
                     "logger.progress_bar=false"]  # fmt: skip
        if args.frames is not None:  # a short run: the warm-up, evaluations and checkpoints scaled down
            small = max(1024, args.frames // 4)
            overrides += [f"collector.total_frames={args.frames}", f"collector.init_random_frames={small}",
                          f"eval.interval_frames={small}", f"checkpoint.interval_frames={small}",
                          "eval.episodes=4"]  # fmt: skip
        cfg = load_train_config("csac", "csac_entropy_shield_project", overrides)
        trainer = OffPolicyTrainer(cfg)
        try:
            trainer.start()
            trainer.run()
        finally:
            trainer.close()
        run, policy_file = Path(runs) / "csac", Path(runs) / "policy_avg.pt"
        checkpoints = list((run / "checkpoints").glob("ckpt_*[0-9].pt"))
        export_loadable_policy(run, policy_file, average=min(5, len(checkpoints)))  # the last checkpoints' mean
        eval_set = load_eval_set("v2val_default")
        eval_set = eval_set.with_overrides(episodes=args.episodes, chunk_size=min(args.episodes, eval_set.chunk_size))
        results = {label: evaluate(spec, eval_set, record_episode=False)
                   for label, spec in (("continuous SAC", str(policy_file)), ("greedy", "greedy"))}  # fmt: skip
    key = "tracking_error_burn_in_m"
    for label, result in results.items():
        est, shield = result.summary[key], result.summary["shield_replaced_step_fraction"]
        print(f"{label}: tracking error after burn-in {est.value:.2f} m [{est.low:.2f}, {est.high:.2f}], "
              f"shield replaced {100 * shield.value:.1f} % of steps")  # fmt: skip
    diff = paired_difference(results["continuous SAC"].per_episode[key], results["greedy"].per_episode[key])
    print(f"continuous SAC - greedy, paired: {diff.value:+.2f} m [{diff.low:+.2f}, {diff.high:+.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
