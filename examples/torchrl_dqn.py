"""A DQN composed by hand from TorchRL parts on the radiolocation env, then scored by bearingrl's
evaluation harness against greedy on the same seeded episodes.

    python examples/torchrl_dqn.py                  # about 100k frames: a few CPU minutes
    python examples/torchrl_dqn.py --frames 2048 --episodes 4   # a smoke run (what the tests do)

What it shows: the batched env with its reward and observation transforms
(``make_radiolocation_env``), a ``QValueActor`` built on the env's *unbatched* action spec (the
batched one has the env's batch dimension in it), ``EGreedyModule``, ``Collector``,
``TensorDictReplayBuffer``, ``DQNLoss`` with ``SoftUpdate``, and ``bearingrl.evaluation.evaluator``
on the policy module with the observation transform it reads (``transform=``).
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import MLP, EGreedyModule, QValueModule
from torchrl.objectives import DQNLoss, SoftUpdate

from bearingrl import EnvConfig
from bearingrl.envs.features import BeliefMeanCovariance, FeaturesConfig
from bearingrl.envs.make import make_radiolocation_env
from bearingrl.evaluation.evaluator import evaluate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=102_400, help="training frames (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    args = parser.parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    world = EnvConfig(backend="fused")  # the default world on the numba simulator
    # 16 envs stepped together; the agent learns from (eq. 10 - 2.5) * 5 and reads the pose
    # and the belief's mean and covariance ("belief_features", 11 numbers)
    env = make_radiolocation_env(
        world,
        batch_size=[16],
        features=FeaturesConfig(mean_cov=True),
        reward_loc=2.5,
        reward_scale=5.0,
        seed=args.seed,
    )
    n_actions = int(env.action_spec_unbatched.space.n)  # 24 headings + stay
    q_net = TensorDictModule(
        torch.nn.Sequential(MLP(in_features=4 + 11, out_features=n_actions, num_cells=[128, 128])),
        in_keys=["observation"],
        out_keys=["action_value"],
    )
    # the network reads one vector: the seeker pose and the belief features, concatenated
    cat = TensorDictModule(
        lambda seeker, feats: torch.cat([seeker, feats], -1),
        in_keys=["seeker", "belief_features"],
        out_keys=["observation"],
    )
    policy = TensorDictSequential(cat, q_net, QValueModule(spec=env.action_spec_unbatched, action_space="categorical"))
    explore = EGreedyModule(env.action_spec_unbatched, eps_init=1.0, eps_end=0.05, annealing_num_steps=args.frames // 2)
    collector = Collector(
        env,
        TensorDictSequential(policy, explore),
        frames_per_batch=256,
        total_frames=args.frames,
        init_random_frames=1024,
        auto_register_policy_transforms=False,  # the env has every transform the policy reads
    )
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=256)
    loss = DQNLoss(policy, delay_value=True, double_dqn=True, action_space=env.action_spec_unbatched)
    loss.make_value_estimator(gamma=0.95)
    target = SoftUpdate(loss, tau=0.02)
    optim = torch.optim.Adam(loss.parameters(), lr=5e-4)

    for i, batch in enumerate(collector):
        buffer.extend(batch.reshape(-1))
        explore.step(batch.numel())
        if len(buffer) >= 1024:
            for _ in range(batch.numel() // 8):  # 1 update per 8 frames
                out = loss(buffer.sample())
                optim.zero_grad()
                out["loss"].backward()
                optim.step()
                target.step()
        if i % 50 == 0:
            print(f"{(i + 1) * batch.numel():>7} frames, mean reward {batch['next', 'reward'].mean():+.3f}", flush=True)
    collector.shutdown()

    # the harness: the same seeded episodes for every policy; the policy module gets the
    # observation transform it was trained with
    kwargs = dict(env_config=world, episodes=args.episodes, chunk_size=min(args.episodes, 50), record_episode=False)
    mine = evaluate(policy, transform=lambda: BeliefMeanCovariance(world), **kwargs)
    greedy = evaluate("greedy", **kwargs)
    for name, result in (("this DQN", mine), ("greedy", greedy)):
        est = result.summary["tracking_error_burn_in_m"]
        print(f"{name}: tracking error after burn-in {est.value:.2f} m [{est.low:.2f}, {est.high:.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
