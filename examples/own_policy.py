"""Score a policy of your own with bearingrl's harness: a hand-written "circle the belief mean"
rule against greedy and random, on the same seeded episodes of a world of your own, with its own
evaluation set file.

    python examples/own_policy.py                 # 200 episodes of the world below
    python examples/own_policy.py --episodes 4    # a smoke run (what the tests do)

A policy is any TensorDict module that writes ``"action"`` (here: a heading index, 0..23 for
the 24 headings east of north, 24 = stay). What it reads beyond the env's own keys comes from
the transform handed to ``evaluate(..., transform=...)``: here ``BeliefMeanCovariance``, whose
``"belief_features"`` start with the belief mean (north, east) over the domain size. The
evaluation set is a YAML file (``bearingrl compare --eval-set FILE`` reads the same file).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule

from bearingrl.envs.features import BeliefMeanCovariance
from bearingrl.evaluation import evaluate, load_eval_set

# A world of your own: noisier bearings, a faster target; everything else the defaults.
EVAL_SET = """\
name: my_world
description: my world, 8 deg bearing noise and a 2.2 m/s target
episodes: 200
seed: 7
chunk_size: 50
burn_in_steps: 20
env:
  sigma_deg: 8.0
  target_speed_mps: 2.2
"""


class CircleTheMean(torch.nn.Module):
    """Fly toward a point ``radius`` metres off the belief mean, to its side: a crude orbit."""

    def __init__(self, domain_m: float, n_headings: int, radius_m: float = 25.0):
        super().__init__()
        self.domain_m, self.n, self.radius_m = domain_m, n_headings, radius_m

    def forward(self, seeker: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        pos = seeker[..., :2] * self.domain_m  # (n, e) in metres
        mean = features[..., :2] * self.domain_m
        away = pos - mean
        dist = away.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        side = torch.stack([-away[..., 1], away[..., 0]], -1) / dist  # perpendicular to the line
        goal = mean + self.radius_m * away / dist + self.radius_m * side
        step = goal - pos
        heading = torch.atan2(step[..., 1], step[..., 0])  # east of north
        return torch.round(heading / (2 * math.pi / self.n)).long() % self.n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=None, help="episodes (default: the set's 200)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "my_world.yaml"
        path.write_text(EVAL_SET)
        eval_set = load_eval_set(path)
    eval_set = eval_set.with_overrides(episodes=args.episodes, chunk_size=min(eval_set.chunk_size, args.episodes))
    world = eval_set.env
    policy = TensorDictModule(
        CircleTheMean(world.domain_size_m, world.n_headings), in_keys=["seeker", "belief_features"], out_keys=["action"]
    )
    results = {  # the same episodes for all three: the set's seed, size, chunks and burn-in
        "circle the mean": evaluate(
            policy, eval_set, transform=lambda: BeliefMeanCovariance(world), record_episode=False
        ),
        "greedy": evaluate("greedy", eval_set, record_episode=False),
        "random": evaluate("random", eval_set, record_episode=False),
    }
    print(f"{eval_set.description}, {eval_set.episodes} episodes:")
    for name, result in results.items():
        err, near = result.summary["tracking_error_burn_in_m"], result.summary["near_collision_step_fraction"]
        ci = f"[{err.low:.2f}, {err.high:.2f}]"
        print(f"  {name:>16}: tracking error {err.value:6.2f} m {ci}, near-collision steps {100 * near.value:.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
