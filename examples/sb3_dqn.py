"""stable-baselines3's DQN on bearingrl's batched vector env, scored by the harness against
random on the same seeded episodes.

    python examples/sb3_dqn.py                    # 40k frames of 16 envs: about a CPU minute
    python examples/sb3_dqn.py --frames 2000 --episodes 4   # a smoke run (what the tests do)

``make_sb3_vec_env`` is SB3's ``VecEnv`` over one batched simulator (``bearingrl.envs.sb3``,
docs/sb3.md). The recipe is what makes the project's own DQN learn: no belief grid (the pose
and the 11 belief features, flattened), the reward centred and scaled (Q-values of order 1), a
short horizon (gamma 0.9), fast soft target updates and exploration over the first 30 %. On
the default world's 50 v1 episodes, two seeds of this recipe beat random beyond a one-sided 95 %
bound (``tests/test_sb3.py``).
"""

from __future__ import annotations

import argparse

import torch


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40_000, help="training frames (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="seed (default: %(default)s)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from stable_baselines3 import DQN

    from bearingrl.envs.sb3 import make_sb3_vec_env
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.evaluation.evaluate import evaluate
    from bearingrl.evaluation.gym_policy import gym_policy

    options = dict(mean_cov=True, belief_grid=False, flatten=True, reward_loc=2.5, reward_scale=5.0)
    env = make_sb3_vec_env(16, backend="fused", **options)
    model = DQN(
        "MlpPolicy",
        env,
        gamma=0.9,
        learning_rate=1e-3,
        batch_size=128,
        tau=0.15,  # per vector step of 16 frames
        target_update_interval=16,
        train_freq=1,
        gradient_steps=2,
        learning_starts=min(1000, args.frames // 2),
        exploration_fraction=0.3,
        policy_kwargs=dict(net_arch=[128, 128]),
        seed=args.seed,
    )
    model.learn(total_timesteps=args.frames)

    world = load_eval_set("v1").env  # the v1 world and its episodes
    kwargs = dict(episodes=args.episodes, chunk_size=min(args.episodes, 50), record_episode=False)
    for name, policy in (("SB3 DQN", gym_policy(model, env_config=world, **options)), ("random", "random")):
        est = evaluate(policy, world, **kwargs).summary["tracking_error_burn_in_m"]
        print(f"{name}: tracking error after burn-in {est.value:.2f} m [{est.low:.2f}, {est.high:.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
