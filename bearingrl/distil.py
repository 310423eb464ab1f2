"""Distil a planner into a network: DAgger over the belief MDP.

A planner that searches (``mcts:...``) can be ahead of greedy at hundreds of milliseconds per
decision; a network decides in under one. ``distil`` trains a network policy (the categorical
actor of a discrete SAC config: its features, shield and network shapes) to choose what the
planner chooses, by data aggregation (DAgger, Ross et al. 2011):

1. **Collect** ``num_envs`` episodes (one batch of envs, one horizon) of the config's training
   world. At every step the *teacher* (the planner) labels the state with its action. In the
   first ``teacher_rounds`` rounds the teacher's action is executed; later, the student's own
   (argmax) action, except that each env-step follows the teacher with probability
   ``beta ** k`` in the ``k``-th student round. So the student is trained on the states its
   own mistakes lead to, which imitation of the teacher's trajectories alone never shows it.
2. **Label safely**: with the shield's safe-action mask (``task.shield.mode: mask``) the label
   is the teacher's action where it is safe, else the safe action of the largest teacher ``Q``
   (the best safe action, what a shield over the teacher would pick), else the student's.
3. **Fit** the student on all the labels so far (cross-entropy of its masked logits; Adam,
   ``epochs`` passes in shuffled mini-batches), from its current weights.

Every round's randomness comes from ``(seed, round)`` (the env's episodes, the teacher's seed,
the follow draws, the mini-batch order), and the state after each round (weights, labels,
log) is saved atomically, so a killed run resumes at its last finished round with the same
numbers as an uninterrupted one. After each round the student is also written as an exported
policy (``policy.pt``, ``bearingrl compare --policies runs/NAME/policy.pt``).

The episodes' seeds (``EPISODE_SEED_BASE`` on) are not those of any evaluation set.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from tensordict import TensorDict

from bearingrl.files import FolderLock, atomic_torch_save, atomic_write_text, check_new_run_folder
from bearingrl.validation import check, check_int, is_number

STATE_FORMAT = "bearingrl-distil-1"
STATE_FILE = "distil_state.pt"
POLICY_FILE = "policy.pt"
LOG_FILE = "rounds.csv"
EPISODE_SEED_BASE = 7_000_000  # env seed = base + 1000 * seed + round
LOG_FIELDS = (
    "round",
    "driver",
    "follow_teacher",
    "labels",
    "labels_total",
    "agreement",
    "tracking_error_m",
    "near_collision_pct",
    "fit_loss",
    "fit_accuracy",
    "seconds",
)


@dataclass
class DistilConfig:
    """How the planner is distilled (module docstring); ``teacher`` is a policy spec."""

    teacher: str = "mcts:iterations=20:depth=9"
    rounds: int = 6
    num_envs: int = 64
    teacher_rounds: int = 1
    beta: float = 0.5
    epochs: int = 20
    batch_size: int = 256
    lr: float = 1.0e-3
    seed: int = 0
    init: str | None = None  # a policy file (or pretrained:NAME) of the same network to start from

    def __post_init__(self) -> None:
        c = type(self).__name__
        check(
            isinstance(self.teacher, str) and self.teacher.strip() != "", f"{c}.teacher", "a policy spec", self.teacher
        )
        check_int(f"{c}.rounds", self.rounds, 1, 1000)
        check_int(f"{c}.num_envs", self.num_envs, 1, 100_000)
        check_int(f"{c}.teacher_rounds", self.teacher_rounds, 0, self.rounds)
        check(is_number(self.beta) and 0 <= self.beta <= 1, f"{c}.beta", "in [0, 1]", self.beta)
        check_int(f"{c}.epochs", self.epochs, 1, 100_000)
        check_int(f"{c}.batch_size", self.batch_size, 1, 10_000_000)
        check(is_number(self.lr) and self.lr > 0, f"{c}.lr", "a number > 0", self.lr)
        check_int(f"{c}.seed", self.seed, 0, 10**6)
        check(
            self.init is None or (isinstance(self.init, str) and self.init != ""),
            f"{c}.init",
            "null or a path",
            self.init,
        )

    def follow_probability(self, round_index: int) -> float:
        """The share of env-steps that execute the teacher's action in round ``round_index`` (from 0)."""
        if round_index < self.teacher_rounds:
            return 1.0
        return float(self.beta ** (round_index - self.teacher_rounds + 1))


def safe_labels(
    teacher_action: torch.Tensor, teacher_q: torch.Tensor, mask: torch.Tensor | None, fallback: torch.Tensor
) -> torch.Tensor:
    """The label of every env ``int64 [B]`` (module docstring, step 2): ``teacher_action [B]``
    where ``mask [B, A]`` allows it (or with no mask), else the allowed action of the largest
    finite ``teacher_q [B, A]`` (``[B, 1]`` of ``-inf``: none), else ``fallback [B]``."""
    if mask is None:
        return teacher_action
    mask = mask.to(torch.bool)
    chosen_ok = mask.gather(-1, teacher_action[:, None])[:, 0]
    teacher_q = teacher_q.expand(mask.shape)
    q = torch.where(mask & torch.isfinite(teacher_q), teacher_q, -math.inf)
    best_safe = q.argmax(-1)
    has_safe = torch.isfinite(q.amax(-1))
    return torch.where(chosen_ok, teacher_action, torch.where(has_safe, best_safe, fallback))


class Distiller:
    """One distillation run in ``run_dir`` (``distil_state.pt``, ``policy.pt``, ``rounds.csv``).

    ``cfg`` is the student's ``TrainConfig`` (a discrete SAC config: world, features, shield,
    network); ``settings`` a ``DistilConfig``. Everything is checked here, before any work."""

    def __init__(self, cfg, settings: DistilConfig, run_dir: str | Path, resume: bool = False):
        from bearingrl.evaluation.policy_spec import PolicyError, parse_policy_spec, prepare_policy
        from bearingrl.training.config import RADIOLOCATION, config_to_dict
        from bearingrl.training.factory import make_algorithm, make_env

        if cfg.algorithm != "sac":
            raise ValueError(
                f"distil's student config must be a discrete SAC one (algorithm sac), got {cfg.algorithm!r}"
            )
        if cfg.task.name != RADIOLOCATION:
            raise ValueError(f"distil needs the radiolocation task, got task.name={cfg.task.name!r}")
        self.cfg, self.settings = cfg, settings
        self.run_dir = Path(run_dir)
        try:
            spec = parse_policy_spec(settings.teacher)
            self.teacher = prepare_policy(spec, cfg.env) if spec.kind == "planner" else None
        except (PolicyError, ValueError) as err:
            raise ValueError(f"DistilConfig.teacher: {err}") from None
        if self.teacher is None or not self.teacher.needs_state or self.teacher.privileged:
            raise ValueError(
                "DistilConfig.teacher must be a planner that reads the belief (mcts:..., greedy), "
                f"got {settings.teacher!r}"
            )
        self.config_dict = config_to_dict(cfg)
        state_path = self.run_dir / STATE_FILE
        self.state: dict[str, Any] = {"round": 0, "data": None, "log": [], "policy": None}
        if state_path.exists():
            if not resume:
                raise ValueError(
                    f"{self.run_dir} already holds a distillation; pass --resume to continue it or choose another name"
                )
            self.state = self._read_state(state_path)
        elif resume:
            raise ValueError(f"nothing to resume: {state_path} does not exist")
        else:
            check_new_run_folder(self.run_dir, "a distillation")
        torch.manual_seed(settings.seed)
        probe = make_env(cfg, seed=EPISODE_SEED_BASE, num_envs=1)
        self.algo = make_algorithm(cfg, probe)
        probe.close()
        self.student = self.algo.policy
        if self.state["policy"] is not None:
            self.student.load_state_dict(self.state["policy"])
        elif settings.init is not None:
            self.student.load_state_dict(initial_weights(settings.init, self.student.state_dict()))
        self.mask_key = self.algo.action_mask_key
        self.keys = [*self.algo.layout.in_keys, *([self.mask_key] if self.mask_key else [])]

    def round_seed(self, round_index: int) -> int:
        """The seed of a round's episodes and teacher (``EPISODE_SEED_BASE + 1000 * seed + round``)."""
        return EPISODE_SEED_BASE + 1000 * self.settings.seed + round_index

    def _read_state(self, path: Path) -> dict[str, Any]:
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # empty, truncated, or pickled objects beyond tensors
            raise ValueError(
                f"{path} is damaged ({type(err).__name__}); the finished rounds' policy.pt and rounds.csv are kept "
                "beside it: start again under another name, with --init of that policy.pt to keep its weights"
            ) from None
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"{path} is not a distillation state ({STATE_FORMAT})")
        differ = [
            f"{part}.{k}"
            for part, theirs, ours in (
                ("settings", state["settings"], asdict(self.settings)),
                ("config", state["config"], self.config_dict),
            )
            for k in sorted(theirs.keys() | ours.keys())
            if theirs.get(k) != ours.get(k)
        ]
        if differ:
            raise ValueError(f"{path} was made with other settings ({', '.join(differ)}); resume with the same ones")
        return state

    # ------------------------------------------------------------------ one round

    @torch.no_grad()
    def collect(self, round_index: int) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        """Run one round's episodes (module docstring, steps 1-2): the labelled observations
        ``{key: [steps * B, ...], "label": int64 [steps * B]}`` and the round's statistics."""
        from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

        from bearingrl.training.factory import make_env

        s = self.settings
        follow_p = s.follow_probability(round_index)
        env = make_env(self.cfg, seed=self.round_seed(round_index), num_envs=s.num_envs)
        teacher = self.teacher.make_module(self.round_seed(round_index))
        gen = torch.Generator().manual_seed(1000 * s.seed + round_index)
        burn_in = min(20, self.cfg.env.horizon - 1)
        rows: dict[str, list[torch.Tensor]] = {k: [] for k in [*self.keys, "label"]}
        agree, errors, near = [], [], []
        td = env.reset()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for step in range(self.cfg.env.horizon):
                own = self.student(td.clone())["action"].reshape(-1)
                planned = teacher(td.clone())
                mask = td.get(self.mask_key) if self.mask_key else None
                chosen = planned["action"].reshape(-1)
                q = planned.get("action_value", None)  # greedy writes none: an unsafe choice falls back
                q = torch.full((chosen.numel(), 1), -math.inf) if q is None else q.reshape(chosen.numel(), -1)
                label = safe_labels(chosen, q, mask, own)
                follow = torch.rand(label.shape, generator=gen) < follow_p
                for k in self.keys:
                    rows[k].append(td.get(k).clone())
                rows["label"].append(label)
                agree.append(own == label)
                td.set("action", torch.where(follow, label, own))
                td = env.step(td)
                if step >= burn_in:
                    errors.append(td.get(("next", "info", "tracking_error")).reshape(-1))
                    near.append(td.get(("next", "info", "near_collision")).reshape(-1).float())
                td = step_mdp(td)
        env.close()
        data = {k: torch.cat(v) for k, v in rows.items()}
        stats = {
            "driver": "teacher" if follow_p == 1.0 else "student",
            "follow_teacher": follow_p,
            "labels": int(data["label"].numel()),
            "agreement": float(torch.cat(agree).float().mean()),
            "tracking_error_m": float(torch.cat(errors).mean()),
            "near_collision_pct": 100.0 * float(torch.cat(near).mean()),
        }
        return data, stats

    def fit(self, data: dict[str, torch.Tensor], round_index: int) -> tuple[float, float]:
        """Cross-entropy of the student's (masked) logits on all labels (module docstring,
        step 3); the last epoch's mean loss and its accuracy."""
        s = self.settings
        gen = torch.Generator().manual_seed(10**6 + 1000 * s.seed + round_index)
        opt = torch.optim.Adam(self.student.parameters(), lr=s.lr)
        n = int(data["label"].numel())
        self.student.train()
        for _ in range(s.epochs):
            order = torch.randperm(n, generator=gen)
            total, correct = 0.0, 0
            for start in range(0, n, s.batch_size):
                idx = order[start : start + s.batch_size]
                batch = TensorDict({k: data[k][idx] for k in self.keys}, batch_size=[idx.numel()])
                logits = self.student(batch)["logits"]
                loss = F.cross_entropy(logits, data["label"][idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * idx.numel()
                correct += int((logits.detach().argmax(-1) == data["label"][idx]).sum())
        self.student.eval()
        return total / n, correct / n

    # ------------------------------------------------------------------ the run

    def run(self, log=print) -> Path:
        """Run the remaining rounds; after each, save the state and the policy (atomically).
        Returns the policy file."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with FolderLock(self.run_dir, "distillation"):  # one writer; FolderBusyError names the holder
            if self.state["round"] == 0 and (self.run_dir / STATE_FILE).exists():
                raise ValueError(f"{self.run_dir} was started by another distillation meanwhile; choose another name")
            return self._run_rounds(log)

    def _run_rounds(self, log) -> Path:
        s = self.settings
        if self.state["round"] >= s.rounds:
            log(f"distil: {self.run_dir} has finished all {s.rounds} rounds; nothing to do")
            return self.run_dir / POLICY_FILE
        for r in range(self.state["round"], s.rounds):
            started = time.perf_counter()
            new, stats = self.collect(r)
            old = self.state["data"]
            data = new if old is None else {k: torch.cat([old[k], new[k]]) for k in new}
            loss, accuracy = self.fit(data, r)
            row = {
                "round": r + 1,
                **stats,
                "labels_total": int(data["label"].numel()),
                "fit_loss": loss,
                "fit_accuracy": accuracy,
                "seconds": time.perf_counter() - started,
            }
            self.state = {
                "format": STATE_FORMAT,
                "settings": asdict(s),
                "config": self.config_dict,
                "round": r + 1,
                "data": data,
                "log": [*self.state["log"], row],
                "policy": self.student.state_dict(),
            }
            self._save()
            log(round_line(row, s.rounds))
        return self.run_dir / POLICY_FILE

    def _save(self) -> None:
        from bearingrl.training.policy_io import write_policy_file

        atomic_torch_save(self.state, self.run_dir / STATE_FILE)
        name = f"{self.run_dir.name}_r{self.state['round']}"
        labels = self.state["data"]["label"].numel()
        write_policy_file(
            self.run_dir / POLICY_FILE,
            self.config_dict,
            self.state["policy"],
            name,
            labels,
            distilled_from=self.settings.teacher,
        )
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=LOG_FIELDS, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: _cell(v) for k, v in row.items()} for row in self.state["log"])
        atomic_write_text(self.run_dir / LOG_FILE, out.getvalue())


def initial_weights(source: str, like: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The weights of the policy ``source`` (a policy file, a run or ``pretrained:NAME``);
    ``ValueError`` unless they have the student's names and shapes (``like``)."""
    from bearingrl.training.policy_io import load_policy, pretrained_path

    path = pretrained_path(source.split(":", 1)[1]) if source.startswith("pretrained:") else source
    if not Path(path).exists():
        raise ValueError(f"DistilConfig.init: no policy file or run folder {source}")
    try:
        weights = load_policy(path).policy.state_dict()
    except (FileNotFoundError, OSError) as err:
        raise ValueError(f"DistilConfig.init: {source} cannot be read ({err})") from None
    same = weights.keys() == like.keys() and all(weights[k].shape == v.shape for k, v in like.items())
    if not same:
        raise ValueError(
            f"DistilConfig.init: {source} is not a policy of the student's network (names or shapes differ)"
        )
    return weights


def round_line(row: dict[str, Any], rounds: int) -> str:
    """One round's progress line."""
    return (
        f"round {row['round']}/{rounds} ({row['driver']} drives, follows the teacher "
        f"{row['follow_teacher']:.0%}): {row['labels']} labels ({row['labels_total']} in all); "
        f"the student agreed with the teacher on {row['agreement']:.1%} of the steps before this fit; "
        f"tracking error {row['tracking_error_m']:.2f} m, near-collision steps {row['near_collision_pct']:.2f} %; "
        f"fit loss {row['fit_loss']:.3f}, accuracy {row['fit_accuracy']:.1%}; {row['seconds']:.0f} s"
    )


def _cell(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def read_log(run_dir: str | Path) -> list[dict[str, str]]:
    """The rows of a run's ``rounds.csv``."""
    with open(Path(run_dir) / LOG_FILE, newline="") as f:
        return list(csv.DictReader(f))


__all__ = ["DistilConfig", "Distiller", "EPISODE_SEED_BASE", "read_log", "safe_labels"]
