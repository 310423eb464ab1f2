"""stable-baselines3's PPO on bearingrl's batched vector env, scored by the harness against
random on the same seeded episodes.

    python examples/sb3_ppo.py                     # 1M frames of 16 envs: about 2 CPU minutes
    python examples/sb3_ppo.py --frames 4096 --episodes 4   # a smoke run (what the tests do)

The same observation and reward as the DQN recipe (``examples/sb3_dqn.py``): the pose and the
11 belief features, flattened, and the reward centred and scaled. PPO needs many more frames
than DQN here; at 200k frames it was worse than random, at 1M it learns (docs/sb3.md has the
seeds and their scores on the 50 v1 episodes).
"""

from __future__ import annotations

import argparse

import torch


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000, help="training frames (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="seed (default: %(default)s)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from stable_baselines3 import PPO

    from bearingrl.envs.sb3 import make_sb3_vec_env
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.evaluation.evaluate import evaluate
    from bearingrl.evaluation.gym_policy import gym_policy

    options = dict(mean_cov=True, belief_grid=False, flatten=True, reward_loc=2.5, reward_scale=5.0)
    env = make_sb3_vec_env(16, backend="fused", **options)
    model = PPO(
        "MlpPolicy",
        env,
        gamma=0.95,
        gae_lambda=0.9,
        n_steps=256,  # per env: 4,096 frames per rollout
        batch_size=512,
        n_epochs=4,
        learning_rate=3e-4,
        ent_coef=0.01,
        clip_range=0.2,
        policy_kwargs=dict(net_arch=[128, 128]),
        seed=args.seed,
    )
    model.learn(total_timesteps=args.frames)

    world = load_eval_set("v1").env  # the v1 world and its episodes
    kwargs = dict(episodes=args.episodes, chunk_size=min(args.episodes, 50), record_episode=False)
    for name, policy in (("SB3 PPO", gym_policy(model, env_config=world, **options)), ("random", "random")):
        est = evaluate(policy, world, **kwargs).summary["tracking_error_burn_in_m"]
        print(f"{name}: tracking error after burn-in {est.value:.2f} m [{est.low:.2f}, {est.high:.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
