"""Belief-space expert iteration: the tree improves the network, the network guides the tree.

The anchor is BetaZero (Moss, Corso, Caers and Kochenderfer, RLC 2024): Monte Carlo tree search
over particle beliefs is the policy improvement operator, and one policy-and-value network
(``policies.policy_value.PolicyValueNet``, over belief summaries) is trained on its output and fed
back as the tree's prior and leaf value, round after round. One round:

1. **Search** ``num_envs`` fresh episodes of the world of the validation set ``eval_set`` (its env
   config; other seeds, ``EPISODE_SEED_BASE`` on), every step with the batched tree
   (``MCTSPolicy``: ``iterations``, ``depth``, ``particles``, ``discount``; from the second round
   with the last network as ``net``: with ``net_prior`` its logits rank the nodes' actions, and its
   value ends a simulation at the tree's edge, ``net_leaf="edge"``, or after the greedy rollout,
   ``"tail"``). With ``search_repeats = R > 1`` every step runs ``R`` independent searches and
   pools them (``pooled_search``): one search of 20 simulations agrees with another on the same
   belief about a third of the time, so its visit counts alone are a noisy target. The choice
   (most visits) is executed, through the safety shield when ``shield`` is on, as the evaluated
   policy will be.
2. **Targets**, at every step: the belief's summary; the policy target
   ``normalize(softmax(Q / tau)^zq * N^zn)`` over the root's visited actions (BetaZero's, with
   ``Q`` scaled to ``[0, 1]`` by its spread among them, so ``tau`` is free of the reward's scale),
   over headings relative to the seeker's as the network's logits are (with ``root="gumbel"``,
   Gumbel search's improved policy, ``policies.gumbel``);
   the value target, the discounted return of the eq. 10 belief rewards the episode then collected
   (the planner's reward of each posterior, ``MCTSPolicy.reward``: nothing reads the true target),
   its tail after the horizon bootstrapped with the last search's value.
3. **Fit** the network (over the belief's summary, and with ``particle_width > 0`` also a pooled
   encoder of ``train_particles`` of its particles), from its current weights, on the targets of
   the last ``replay_rounds`` rounds: cross-entropy to the policy target plus ``value_weight``
   times the squared error of the value over ``(1 / (1 - discount))^2`` (Adam, ``epochs`` passes in
   shuffled mini-batches).
4. **Validate** on the first ``val_episodes`` episodes of ``eval_set``: greedy (once), the network
   alone (``pvnet:file=...``) and the tree with it (``mcts:...:net=...``), all with the shield when
   it is on, paired on the same episodes; the round's row in ``rounds.csv`` is the curve.

The searches run in chunks of ``chunk_envs`` episodes (0: one batch of ``num_envs``), each seeded
from the round's seed and its place, here or as tasks of a Ray cluster (``address``), with the same
numbers. Every round's randomness comes from ``(seed, round)``; the state after each round (weights,
targets, log) is saved atomically with the round's network (``net_r{k}.pt``, and ``net.pt`` for the
newest), so a killed run resumes at its last finished round with the same numbers.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from bearingrl.files import FolderLock, atomic_torch_save, atomic_write_text, check_new_run_folder
from bearingrl.validation import check, check_int, is_number

STATE_FORMAT = "bearingrl-exit-1"
STATE_FILE = "exit_state.pt"
NET_FILE = "net.pt"
LOG_FILE = "rounds.csv"
EPISODE_SEED_BASE = 8_000_000  # env seed = base + 1000 * seed + round; no evaluation set uses these
LOG_FIELDS = (
    "round",
    "guided",
    "targets",
    "targets_fitted",
    "search_error_m",
    "search_near_collision_pct",
    "fit_policy_loss",
    "fit_value_rmse",
    "val_greedy_m",
    "val_net_m",
    "val_net_delta_m",
    "val_net_delta_low",
    "val_net_delta_high",
    "val_tree_m",
    "val_tree_delta_m",
    "val_tree_delta_low",
    "val_tree_delta_high",
    "val_net_near_pct",
    "val_tree_near_pct",
    "val_greedy_near_pct",
    "seconds",
)


@dataclass
class ExItConfig:
    """How expert iteration runs (module docstring)."""

    eval_set: str = "v2val_front_back"
    rounds: int = 5
    num_envs: int = 64
    iterations: int = 20
    depth: int = 9
    particles: int = 200
    discount: float = 0.95
    shield: bool = True
    net_prior: bool = True
    net_leaf: str = "edge"
    root: str = "uct"
    considered: int = 8
    tau: float = 0.25
    zq: float = 1.0
    zn: float = 1.0
    replay_rounds: int = 3
    epochs: int = 100
    batch_size: int = 256
    lr: float = 1.0e-3
    value_weight: float = 1.0
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    particle_width: int = 0
    train_particles: int = 64
    val_episodes: int = 128
    chunk_envs: int = 0
    search_repeats: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        c = type(self).__name__
        check(isinstance(self.eval_set, str) and self.eval_set != "", f"{c}.eval_set", "a set's name", self.eval_set)
        check_int(f"{c}.rounds", self.rounds, 1, 1000)
        check_int(f"{c}.num_envs", self.num_envs, 1, 100_000)
        check_int(f"{c}.iterations", self.iterations, 1, 100_000)
        check_int(f"{c}.depth", self.depth, 1, 1000)
        check_int(f"{c}.particles", self.particles, 1, 1_000_000)
        check(is_number(self.discount) and 0 < self.discount < 1, f"{c}.discount", "in (0, 1)", self.discount)
        check(isinstance(self.shield, bool), f"{c}.shield", "true or false", self.shield)
        check(isinstance(self.net_prior, bool), f"{c}.net_prior", "true or false", self.net_prior)
        check(self.net_leaf in ("edge", "tail"), f"{c}.net_leaf", "'edge' or 'tail'", self.net_leaf)
        check(self.root in ("uct", "gumbel"), f"{c}.root", "'uct' or 'gumbel'", self.root)
        check_int(f"{c}.considered", self.considered, 1, 1000)
        check(is_number(self.tau) and self.tau > 0, f"{c}.tau", "a number > 0", self.tau)
        for name in ("zq", "zn"):
            value = getattr(self, name)
            check(is_number(value) and 0 <= value <= 10, f"{c}.{name}", "in [0, 10]", value)
        check_int(f"{c}.replay_rounds", self.replay_rounds, 1, 1000)
        check_int(f"{c}.epochs", self.epochs, 1, 100_000)
        check_int(f"{c}.batch_size", self.batch_size, 1, 10_000_000)
        check(is_number(self.lr) and self.lr > 0, f"{c}.lr", "a number > 0", self.lr)
        check(is_number(self.value_weight) and self.value_weight >= 0, f"{c}.value_weight", ">= 0", self.value_weight)
        ok = isinstance(self.hidden, (list, tuple)) and len(self.hidden) > 0
        ok = ok and all(isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= 4096 for h in self.hidden)
        check(ok, f"{c}.hidden", "a list of integers in [1, 4096]", self.hidden)
        check_int(f"{c}.particle_width", self.particle_width, 0, 4096)
        check_int(f"{c}.train_particles", self.train_particles, 1, 100_000)
        check_int(f"{c}.val_episodes", self.val_episodes, 0, 1_000_000)
        check_int(f"{c}.chunk_envs", self.chunk_envs, 0, 100_000)
        check_int(f"{c}.search_repeats", self.search_repeats, 1, 64)
        check(self.search_repeats == 1 or self.root == "uct", f"{c}.search_repeats", "1 with the Gumbel root",
              self.search_repeats)  # fmt: skip
        check_int(f"{c}.seed", self.seed, 0, 10**6)

    def tree_spec(self, net: str | Path | None) -> str:
        """The tree's policy spec, with ``net`` when given (and the shield when it is on)."""
        spec = f"mcts:iterations={self.iterations}:depth={self.depth}:particles={self.particles}"
        spec += f":discount={self.discount}"
        if self.root == "gumbel":
            spec += f":root=gumbel:considered={self.considered}"
        if net is not None:
            spec += f":net={net}:net_prior={str(self.net_prior).lower()}:net_leaf={self.net_leaf}"
        return spec + ("+shield" if self.shield else "")

    def net_spec(self, net: str | Path) -> str:
        return f"pvnet:file={net}" + ("+shield" if self.shield else "")


def search_targets(q: torch.Tensor, visits: torch.Tensor, tau: float, zq: float, zn: float) -> torch.Tensor:
    """The policy target ``[B, A]`` from the root's ``Q`` and visit counts ``[B, A]``:
    ``normalize(softmax(Qs / tau)^zq * N^zn)`` over the visited actions, ``Qs`` being ``Q``
    scaled to ``[0, 1]`` by its range among them (zero for the unvisited)."""
    from bearingrl.policies.gumbel import range_scaled

    tried = visits > 0
    log_p = zq * torch.log_softmax(torch.where(tried, range_scaled(q, visits) / tau, -math.inf), -1)
    log_p = log_p + zn * visits.clamp_min(1e-30).log()
    return torch.softmax(torch.where(tried, log_p, -math.inf), -1)


def discounted_returns(rewards: torch.Tensor, tail: torch.Tensor, discount: float) -> torch.Tensor:
    """``G_t = r_{t+1} + gamma r_{t+2} + ... + gamma^{T-t} tail`` for ``rewards [T, B]`` (the
    reward after each step's action) and the value after the last step ``tail [B]`` -> ``[T, B]``."""
    out = torch.empty_like(rewards)
    g = tail
    for t in range(rewards.shape[0] - 1, -1, -1):  # over steps (a recursion), never over envs
        g = rewards[t] + discount * g
        out[t] = g
    return out


CHUNK_SEED_STRIDE = 1_000_003  # chunk c of a round: its seed + c * stride (chunk 0: the round's seed)


@torch.no_grad()
def search_episodes(
    s: ExItConfig, cfg, burn_in: int, seed: int, envs: int, payload: dict[str, Any] | None
) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
    """Search ``envs`` episodes of world ``cfg`` seeded ``seed`` with the tree of ``s`` (guided
    by the network of ``payload``, a ``save_network`` file's contents, when given): the targets
    and the tracking errors and near-collision flags of every env-step after burn-in."""
    from torchrl.envs.utils import step_mdp

    from bearingrl.envs import RadiolocationEnv
    from bearingrl.envs.shield import SafetyShield
    from bearingrl.policies.greedy import read_belief_state
    from bearingrl.policies.mcts import MCTSPolicy, systematic_subsample
    from bearingrl.policies.policy_value import belief_summary, network_from_payload, particle_points, to_relative

    env = RadiolocationEnv(cfg, batch_size=[envs], seed=seed, emit_state=True)
    trees = [
        MCTSPolicy(
            cfg,
            iterations=s.iterations,
            depth=s.depth,
            particles=s.particles,
            discount=s.discount,
            seed=seed + REPEAT_SEED_STRIDE * k,
            net_prior=s.net_prior,
            net_leaf=s.net_leaf,
            root=s.root,
            considered=s.considered,
        )  # fmt: skip
        for k in range(s.search_repeats)
    ]
    if payload is not None:
        net = network_from_payload(payload)
        for tree in trees:
            tree.use_network(net, f"round {payload['info'].get('round')}")
    tree = trees[0]
    shield = SafetyShield(cfg) if s.shield else None
    summaries, points, policies, values, rewards, errors, near = [], [], [], [], [], [], []
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for step in range(cfg.horizon):
        particles, weights, seeker = read_belief_state(td, "exit")
        q, visits, chosen, improved = pooled_search(trees, particles, weights, seeker)
        summaries.append(belief_summary(particles, weights, seeker, cfg))
        if s.particle_width:  # the belief as the encoder's points: equally weighted, by systematic resampling
            u = torch.rand(weights.shape[0], generator=gen)
            kept = systematic_subsample(particles, weights, s.train_particles, u).permute(1, 2, 0)
            points.append(particle_points(kept, seeker, cfg))
        target = improved if improved is not None else search_targets(q, visits, s.tau, s.zq, s.zn)
        policies.append(to_relative(target, seeker))
        values.append((q * visits).sum(-1) / visits.sum(-1).clamp_min(1.0))
        td.set("action", chosen)
        td.set("action_value", torch.where(visits > 0, q, -math.inf))
        if shield is not None:
            shield.apply(td)
        td = env.step(td)
        nxt = td.get("next")
        p2, w2, s2 = read_belief_state(nxt, "exit")
        rewards.append(tree.reward(p2.permute(2, 0, 1), w2[:, None], s2[:, None])[:, 0])
        if step >= burn_in:
            errors.append(nxt.get(("info", "tracking_error")).reshape(-1))
            near.append(nxt.get(("info", "near_collision")).reshape(-1).float())
        td = step_mdp(td)
    env.close()
    returns = discounted_returns(torch.stack(rewards), values[-1], s.discount)
    data = {
        **({"points": torch.cat(points)} if points else {}),
        "summary": torch.cat(summaries),
        "policy": torch.cat(policies),
        "value": returns.reshape(-1),
    }
    return data, (torch.cat(errors), torch.cat(near))


REPEAT_SEED_STRIDE = 7919  # the k-th repeated search of a step: the chunk's seed + k * stride


def pooled_search(trees, particles, weights, seeker):
    """``RootResult`` of one search per tree on the same beliefs, pooled: visits summed, ``Q``
    their visit-weighted mean, the choice the most pooled visits (ties: the larger ``Q``); one
    tree's result as it is."""
    from bearingrl.policies.mcts import RootResult, most_visited

    if len(trees) == 1:
        return trees[0].search_roots(particles, weights, seeker)
    found = [tree.search_roots(particles, weights, seeker) for tree in trees]
    visits = torch.stack([f.visits for f in found]).sum(0)
    q = torch.stack([f.q * f.visits for f in found]).sum(0) / visits.clamp_min(1.0)
    return RootResult(q, visits, most_visited(q, visits), None)


def _on_cluster(args: list[tuple], address: str) -> list:
    """``search_episodes(*a)`` for every ``a`` in ``args`` as tasks of the Ray cluster at
    ``address``, in order."""
    from bearingrl.evaluation.parallel import ray_cluster

    with ray_cluster(address) as ray:
        remote = ray.remote(num_cpus=1, max_retries=2)(_search_task)
        return ray.get([remote.remote(*a) for a in args])


def _search_task(*args):
    """A Ray task's body: one torch thread, then ``search_episodes``."""
    torch.set_num_threads(1)
    return search_episodes(*args)


def _cell(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


class ExpertIteration:
    """One expert-iteration run in ``run_dir`` (``exit_state.pt``, ``net.pt``, ``net_r{k}.pt``,
    ``rounds.csv``); with ``address``, the searches' chunks run on that Ray cluster. Everything is
    checked here, before any work."""

    def __init__(self, settings: ExItConfig, run_dir: str | Path, resume: bool = False, address: str | None = None):
        from bearingrl.envs.radiolocation import discrete_directions
        from bearingrl.evaluation.eval_set import load_eval_set
        from bearingrl.policies.policy_value import PolicyValueNet

        self.settings = s = settings
        self.run_dir = Path(run_dir)
        self.address = address
        self.eval_set = load_eval_set(s.eval_set)
        self.env_config = self.eval_set.env
        if self.env_config.action_space != "discrete":
            raise ValueError(
                f"expert iteration plans over discrete actions; {s.eval_set}'s are {self.env_config.action_space}"
            )
        if s.val_episodes > self.eval_set.episodes:
            raise ValueError(
                f"ExItConfig.val_episodes must be in [0, {self.eval_set.episodes}] ({s.eval_set}'s episodes), "
                f"got {s.val_episodes}"
            )
        self.n_actions = discrete_directions(self.env_config.n_headings).shape[0]
        state_path = self.run_dir / STATE_FILE
        self.state: dict[str, Any] = {"round": 0, "data": [], "log": [], "net": None, "greedy": None}
        if state_path.exists():
            if not resume:
                raise ValueError(
                    f"{self.run_dir} already holds an expert iteration; "
                    "pass --resume to continue it or choose another name"
                )
            self.state = self._read_state(state_path)
        elif resume:
            raise ValueError(f"nothing to resume: {state_path} does not exist")
        else:
            check_new_run_folder(self.run_dir, "an expert iteration")
        torch.manual_seed(s.seed)
        self.net = PolicyValueNet(
            self.n_actions, tuple(s.hidden), value_scale=1.0 / (1.0 - s.discount), particle_width=s.particle_width
        )
        if self.state["net"] is not None:
            self.net.load_state_dict(self.state["net"])

    def round_seed(self, round_index: int) -> int:
        """The seed of a round's episodes and tree (``EPISODE_SEED_BASE + 1000 * seed + round``)."""
        return EPISODE_SEED_BASE + 1000 * self.settings.seed + round_index

    def net_path(self, round_index: int) -> Path:
        """The network after round ``round_index`` (from 1)."""
        return self.run_dir / f"net_r{round_index}.pt"

    def _read_state(self, path: Path) -> dict[str, Any]:
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:
            raise ValueError(
                f"{path} is damaged ({type(err).__name__}); the finished rounds' networks and rounds.csv are kept "
                "beside it: start again under another name"
            ) from None
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"{path} is not an expert-iteration state ({STATE_FORMAT})")
        theirs, ours = state["settings"], asdict(self.settings)
        differ = [k for k in sorted(theirs.keys() | ours.keys()) if theirs.get(k) != ours.get(k)]
        if differ:
            raise ValueError(f"{path} was made with other settings ({', '.join(differ)}); resume with the same ones")
        return state

    # ------------------------------------------------------------------ one round

    def search(self, round_index: int, net: Path | None) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        """Steps 1-2 of the module docstring, in chunks of ``chunk_envs`` episodes (here, or as
        tasks of the Ray cluster at ``address``; the same numbers either way): ``{"summary"
        [T*B, 14], "policy" [T*B, A], "value" [T*B]}`` (and ``"points"``) and the round's
        statistics."""
        s = self.settings
        seed = self.round_seed(round_index)
        size = s.chunk_envs or s.num_envs
        count = -(-s.num_envs // size)
        chunks = [(seed + CHUNK_SEED_STRIDE * c, min(size, s.num_envs - c * size)) for c in range(count)]
        payload = None if net is None else torch.load(net, map_location="cpu", weights_only=True)
        burn_in = min(self.eval_set.burn_in_steps, self.env_config.horizon - 1)
        args = [(s, self.env_config, burn_in, chunk_seed, envs, payload) for chunk_seed, envs in chunks]
        parts = _on_cluster(args, self.address) if self.address is not None else [search_episodes(*a) for a in args]
        data = {k: torch.cat([part[0][k] for part in parts]) for k in parts[0][0]}
        errors = torch.cat([part[1][0] for part in parts])
        near = torch.cat([part[1][1] for part in parts])
        stats = {
            "guided": net is not None,
            "targets": int(data["value"].numel()),
            "search_error_m": float(errors.mean()),
            "search_near_collision_pct": 100.0 * float(near.mean()),
        }
        return data, stats

    def fit(self, data: dict[str, torch.Tensor], round_index: int) -> tuple[float, float]:
        """Step 3: the last epoch's mean policy cross-entropy and value RMSE (in return units)."""
        s = self.settings
        gen = torch.Generator().manual_seed(10**6 + 1000 * s.seed + round_index)
        opt = torch.optim.Adam(self.net.parameters(), lr=s.lr)
        n = int(data["value"].numel())
        scale = self.net.value_scale
        self.net.train()
        for _ in range(s.epochs):
            order = torch.randperm(n, generator=gen)
            policy_total, value_total = 0.0, 0.0
            for start in range(0, n, s.batch_size):
                idx = order[start : start + s.batch_size]
                points = data["points"][idx] if "points" in data else None
                logits, value = self.net(data["summary"][idx], points)
                policy_loss = -(data["policy"][idx] * F.log_softmax(logits, -1)).sum(-1).mean()
                value_err = (value - data["value"][idx]) / scale
                loss = policy_loss + s.value_weight * value_err.square().mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                policy_total += float(policy_loss.detach()) * idx.numel()
                value_total += float(value_err.detach().square().sum())
        self.net.eval()
        return policy_total / n, math.sqrt(value_total / n) * scale

    def validate(self, net: Path) -> dict[str, float]:
        """Step 4: greedy, the network alone and the tree with it on the first ``val_episodes``
        episodes of the validation set, paired (differences from greedy with their 95 % intervals)."""
        from bearingrl.evaluation.evaluator import evaluate
        from bearingrl.stats.metrics import paired_difference

        s = self.settings
        if s.val_episodes == 0:
            return {}
        val = self.eval_set.with_overrides(episodes=s.val_episodes)
        key, near_key = "tracking_error_burn_in_m", "near_collision_step_fraction"
        if self.state.get("greedy") is None:
            result = evaluate("greedy+shield" if s.shield else "greedy", val, record_episode=False)
            self.state["greedy"] = {k: torch.as_tensor(result.per_episode[k]) for k in (key, near_key)}
        greedy = {k: v.numpy() for k, v in self.state["greedy"].items()}
        row: dict[str, float] = {
            "val_greedy_m": float(greedy[key].mean()),
            "val_greedy_near_pct": 100.0 * float(greedy[near_key].mean()),
        }
        for tag, spec in (("net", s.net_spec(net)), ("tree", s.tree_spec(net))):
            result = evaluate(spec, val, record_episode=False)
            errors = np.asarray(result.per_episode[key])
            delta = paired_difference(errors, greedy[key])
            row.update({
                f"val_{tag}_m": float(errors.mean()),
                f"val_{tag}_delta_m": delta.value,
                f"val_{tag}_delta_low": delta.low,
                f"val_{tag}_delta_high": delta.high,
                f"val_{tag}_near_pct": 100.0 * float(np.mean(result.per_episode[near_key])),
            })  # fmt: skip
        return row

    # ------------------------------------------------------------------ the run

    def run(self, log=print) -> Path:
        """Run the remaining rounds; after each, save the state, the networks and the log
        (atomically). Returns the newest network's file."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with FolderLock(self.run_dir, "expert iteration"):
            if self.state["round"] == 0 and (self.run_dir / STATE_FILE).exists():
                raise ValueError(
                    f"{self.run_dir} was started by another expert iteration meanwhile; choose another name"
                )
            return self._run_rounds(log)

    def _run_rounds(self, log) -> Path:
        s = self.settings
        if self.state["round"] >= s.rounds:
            log(f"expert iteration: {self.run_dir} has finished all {s.rounds} rounds; nothing to do")
            return self.run_dir / NET_FILE
        for r in range(self.state["round"], s.rounds):
            started = time.perf_counter()
            previous = self.net_path(r) if r > 0 else None
            new, stats = self.search(r, previous)
            kept = [*self.state["data"], new][-s.replay_rounds :]
            data = {k: torch.cat([d[k] for d in kept]) for k in new}
            policy_loss, value_rmse = self.fit(data, r)
            from bearingrl.policies.policy_value import save_network

            info = {"settings": asdict(s), "round": r + 1}
            save_network(self.net_path(r + 1), self.net, self.env_config, info)
            row = {
                "round": r + 1,
                **stats,
                "targets_fitted": int(data["value"].numel()),
                "fit_policy_loss": policy_loss,
                "fit_value_rmse": value_rmse,
                **self.validate(self.net_path(r + 1)),
                "seconds": time.perf_counter() - started,
            }
            self.state = {
                "format": STATE_FORMAT,
                "settings": asdict(s),
                "round": r + 1,
                "data": kept,
                "log": [*self.state["log"], row],
                "net": self.net.state_dict(),
                "greedy": self.state.get("greedy"),
            }
            self._save(info)
            log(round_line(row, s.rounds))
        return self.run_dir / NET_FILE

    def _save(self, info: dict[str, Any]) -> None:
        from bearingrl.policies.policy_value import save_network

        atomic_torch_save(self.state, self.run_dir / STATE_FILE)
        save_network(self.run_dir / NET_FILE, self.net, self.env_config, info)
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=LOG_FIELDS, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: _cell(v) for k, v in row.items()} for row in self.state["log"])
        atomic_write_text(self.run_dir / LOG_FILE, out.getvalue())


def round_line(row: dict[str, Any], rounds: int) -> str:
    """One progress line per finished round."""
    line = (
        f"expert iteration round {row['round']}/{rounds}: {row['targets']} targets "
        f"({'guided' if row['guided'] else 'plain'} tree, error {row['search_error_m']:.2f} m), "
        f"fit CE {row['fit_policy_loss']:.3f} value RMSE {row['fit_value_rmse']:.2f}"
    )
    if "val_net_m" in row:
        line += (
            f"; validation: greedy {row['val_greedy_m']:.2f} m, net {row['val_net_m']:.2f} "
            f"({row['val_net_delta_m']:+.2f}), tree+net {row['val_tree_m']:.2f} ({row['val_tree_delta_m']:+.2f})"
        )
    return line + f" [{row['seconds']:.0f} s]"


def read_log(run_dir: str | Path) -> list[dict[str, str]]:
    """The rows of a run's ``rounds.csv``."""
    with open(Path(run_dir) / LOG_FILE, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


__all__ = [
    "EPISODE_SEED_BASE",
    "ExItConfig",
    "ExpertIteration",
    "LOG_FIELDS",
    "discounted_returns",
    "search_episodes",
    "read_log",
    "pooled_search",
    "round_line",
    "search_targets",
]
