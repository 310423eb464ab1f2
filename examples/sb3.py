"""stable-baselines3's DQN or PPO on bearingrl's batched vector env, scored by the harness
against greedy and random on the same seeded validation episodes, with the paired difference
from greedy.

    python examples/sb3.py --algo dqn        # 40k frames of 16 envs: about a CPU minute
    python examples/sb3.py --algo ppo        # 1M frames: about 2 CPU minutes
    python examples/sb3.py --algo ppo --frames 4096 --episodes 4   # a smoke run (what the tests do)

``make_sb3_vec_env`` is SB3's ``VecEnv`` over one batched simulator (``bearingrl.envs.sb3``,
docs/sb3.md). ``RECIPES`` there holds the hyper-parameters that learn, with ``OPTIONS`` (the
pose and the 11 belief features, flattened, and the reward centred and scaled): what makes
the project's own DQN learn. PPO needs many more frames than DQN here: at 200k it was worse
than random, at 1M every seed tried beat it (docs/sb3.md).
"""

from __future__ import annotations

import argparse

import torch


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=["dqn", "ppo"], default="dqn", help="SB3 learner (default: %(default)s)")
    parser.add_argument("--frames", type=int, default=None, help="training frames (default: the recipe's)")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="seed (default: %(default)s)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from stable_baselines3 import DQN, PPO

    from bearingrl.envs.sb3 import OPTIONS, RECIPE_FRAMES, RECIPES, make_sb3_vec_env
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.evaluation.evaluator import evaluate
    from bearingrl.evaluation.gym_policy import gym_policy
    from bearingrl.stats.metrics import paired_difference

    frames = args.frames if args.frames is not None else RECIPE_FRAMES[args.algo]
    recipe = dict(RECIPES[args.algo])
    if "learning_starts" in recipe:  # a short run still learns from its second half
        recipe["learning_starts"] = min(recipe["learning_starts"], frames // 2)
    learner = {"dqn": DQN, "ppo": PPO}[args.algo]
    model = learner("MlpPolicy", make_sb3_vec_env(16, backend="fused", **OPTIONS), seed=args.seed, **recipe)
    model.learn(total_timesteps=frames)

    # the validation episodes of the default world (v2val_default), the same for every policy
    eval_set = load_eval_set("v2val_default")
    eval_set = eval_set.with_overrides(episodes=args.episodes, chunk_size=min(args.episodes, eval_set.chunk_size))
    name = f"SB3 {args.algo.upper()}"
    results = {}
    for label, policy in ((name, gym_policy(model, env_config=eval_set.env, **OPTIONS)), ("greedy", "greedy"),
                          ("random", "random")):  # fmt: skip
        results[label] = evaluate(policy, eval_set, record_episode=False)
        est = results[label].summary["tracking_error_burn_in_m"]
        print(f"{label}: tracking error after burn-in {est.value:.2f} m [{est.low:.2f}, {est.high:.2f}]")
    key = "tracking_error_burn_in_m"
    diff = paired_difference(results[name].per_episode[key], results["greedy"].per_episode[key])
    print(f"{name} - greedy, paired over the same episodes: {diff.value:+.2f} m [{diff.low:+.2f}, {diff.high:+.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
