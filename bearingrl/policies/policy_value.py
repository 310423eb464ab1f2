"""A policy-and-value network over belief summaries: the tree's prior and leaf value, and a policy.

Belief-space expert iteration (``bearingrl.expert_iteration``; BetaZero, Moss et al. 2024) trains
one network to do two jobs in the tree planner (``MCTSPolicy(..., net=FILE)``): its **policy
head** ranks a node's actions for progressive widening (what greedy's one-step estimate does
otherwise), and its **value head** estimates the discounted eq. 10 return from a belief, so a
simulation that leaves the tree stops there instead of rolling out to ``depth``. Alone, the
network is a policy (planner ``pvnet:file=FILE``): the argmax of its logits, under a millisecond.

It reads what the tree has at every node, a particle set and a seeker pose, summarised as
``SUMMARY_NAMES`` (14 numbers, all O(1)), every one in the seeker's frame: the belief's mean offset
and spread, its velocity's, the way to the domain's centre, the nearest wall and the belief mass
within the safe distance. A summary of mean and spread is what BetaZero's network reads
("important to capture uncertainty in belief"). Its logits are over headings *relative to the
seeker's* (``to_absolute`` turns them into the env's actions): what lies ahead looks the same
whichever way the seeker faces, and the front/back sensor measures in that frame.

A network file (``save_network``) holds the weights, the layer sizes, the env config's fields the
summary depends on, and the loop's provenance; ``load_network`` checks its format and that it was
made for as many actions as the env has.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from bearingrl.config import EnvConfig
from bearingrl.envs.features import feature_scales, seeker_frame
from bearingrl.envs.radiolocation import discrete_directions
from bearingrl.policies.greedy import STATE_KEYS, read_belief_state
from bearingrl.sim.belief import collision_fraction

NETWORK_FORMAT = "bearingrl-policy-value-2"
SUMMARY_NAMES = (
    "mean_forward/L",
    "mean_right/L",
    "mean_distance/L",
    "std_forward/L",
    "std_right/L",
    "corr_forward_right",
    "mean_v_forward/v",
    "mean_v_right/v",
    "std_v_forward/v",
    "std_v_right/v",
    "centre_forward/L",
    "centre_right/L",
    "nearest_wall/L",
    "mass_within_d",
)


def _rotated_moments(
    x: torch.Tensor, w: torch.Tensor, sin_h: torch.Tensor, cos_h: torch.Tensor
) -> tuple[torch.Tensor, ...]:
    """Weighted mean and covariance of ``(n, e)`` pairs ``x [R, n, 2]`` (weights ``[R, n]``)
    in the seeker's frame: ``(mean_f, mean_r, var_f, var_r, cov_fr)``, each ``[R]``."""
    mean = (x * w[..., None]).sum(-2)
    c = x - mean[:, None]
    vn = (c[..., 0].square() * w).sum(-1)
    ve = (c[..., 1].square() * w).sum(-1)
    cne = (c[..., 0] * c[..., 1] * w).sum(-1)
    cc, ss, cs = cos_h.square(), sin_h.square(), cos_h * sin_h
    mean_f, mean_r = seeker_frame(mean[:, 0], mean[:, 1], sin_h, cos_h)
    var_f = cc * vn + ss * ve + 2 * cs * cne
    var_r = ss * vn + cc * ve - 2 * cs * cne
    cov_fr = cs * (ve - vn) + (cc - ss) * cne
    return mean_f, mean_r, var_f.clamp_min(0.0), var_r.clamp_min(0.0), cov_fr


def belief_summary(
    particles: torch.Tensor, weights: torch.Tensor | None, seeker: torch.Tensor, config: EnvConfig
) -> torch.Tensor:
    """``SUMMARY_NAMES`` of beliefs, all in the seeker's frame (forward along its heading, right
    to its right): ``particles [R, n, 4]`` (weights ``[R, n]``, or ``None`` for equally weighted
    ones) and ``seeker [R, 3]`` -> ``[R, 14]``. What lies ahead looks the same whichever way the
    seeker faces, so the network's logits are over headings relative to its own
    (``to_absolute``)."""
    size, speed = feature_scales(config)
    n = particles.shape[-2]
    w = torch.full(particles.shape[:-1], 1.0 / n, device=particles.device) if weights is None else weights
    sin_h, cos_h = seeker[:, 2].sin(), seeker[:, 2].cos()
    offset = particles[..., :2] - seeker[:, None, :2]
    pf, pr, vf, vr, cfr = _rotated_moments(offset, w, sin_h, cos_h)
    uf, ur, wf, wr, _ = _rotated_moments(particles[..., 2:], w, sin_h, cos_h)
    std_f, std_r = vf.sqrt(), vr.sqrt()
    centre_f, centre_r = seeker_frame(size / 2 - seeker[:, 0], size / 2 - seeker[:, 1], sin_h, cos_h)
    wall = torch.stack((seeker[:, 0], size - seeker[:, 0], seeker[:, 1], size - seeker[:, 1]), -1).amin(-1)
    near = collision_fraction(particles.permute(2, 0, 1), seeker, config.safe_distance_m, w)
    return torch.stack(
        (
            pf / size,
            pr / size,
            torch.sqrt(pf.square() + pr.square()) / size,
            std_f / size,
            std_r / size,
            (cfr / (std_f * std_r).clamp_min(1e-6)).clamp(-1.0, 1.0),
            uf / speed,
            ur / speed,
            wf.sqrt() / speed,
            wr.sqrt() / speed,
            centre_f / size,
            centre_r / size,
            wall / size,
            near,
        ),
        -1,
    )


def heading_index(seeker: torch.Tensor, n_headings: int) -> torch.Tensor:
    """The discrete heading nearest each seeker's ``[R, 3]`` -> ``int64 [R]`` (action ``k`` heads
    ``k * 360 / n_headings`` degrees east of north)."""
    step = 2.0 * math.pi / n_headings
    return torch.round(seeker[:, 2] / step).long() % n_headings


def _heading_gather(values: torch.Tensor, seeker: torch.Tensor, sign: int) -> torch.Tensor:
    """``values [R, n_headings + 1]`` with its heading columns rolled by ``sign`` times each row's
    heading index (the null action, last, stays)."""
    n_headings = values.shape[-1] - 1
    k = torch.arange(n_headings, device=values.device)
    source = (k[None, :] - sign * heading_index(seeker, n_headings)[:, None]) % n_headings
    return torch.cat((values[:, :n_headings].gather(1, source), values[:, n_headings:]), -1)


def to_absolute(relative: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
    """Scores over headings relative to each seeker's (column ``j``: ``j`` steps clockwise of its
    heading; null last) -> the env's actions (column ``k``: heading ``k``), ``[R, A]``."""
    return _heading_gather(relative, seeker, 1)


def to_relative(absolute: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
    """The inverse of ``to_absolute`` (a policy target over the env's actions -> relative)."""
    return _heading_gather(absolute, seeker, -1)


def particle_points(particles: torch.Tensor, seeker: torch.Tensor, config: EnvConfig) -> torch.Tensor:
    """Each particle ``[R, n, 4]`` in the seeker's frame, scaled: ``[R, n, 4]`` = offset forward
    and right over ``L``, velocity forward and right over the prior's speed range."""
    size, speed = feature_scales(config)
    sin_h, cos_h = seeker[:, 2].sin()[:, None], seeker[:, 2].cos()[:, None]
    f, r = seeker_frame(particles[..., 0] - seeker[:, None, 0], particles[..., 1] - seeker[:, None, 1], sin_h, cos_h)
    vf, vr = seeker_frame(particles[..., 2], particles[..., 3], sin_h, cos_h)
    return torch.stack((f / size, r / size, vf / speed, vr / speed), -1)


class PolicyValueNet(nn.Module):
    """From a belief to ``A`` action logits and one value: an MLP over ``SUMMARY_NAMES`` and,
    with ``particle_width > 0``, a pooled particle encoder beside it (DeepSets: each particle in
    the seeker's frame, ``particle_points``, through a two-layer MLP of that width, averaged with
    the belief's weights), so the network sees the belief's shape (two lobes of a front/back
    ambiguity), not only its mean and spread.

    Args:
        n_actions: ``A`` (the env's ``n_headings + 1``).
        hidden: widths of the shared hidden layers (ReLU).
        value_scale: the value head's output is multiplied by it, so the raw output stays O(1)
            for returns of about ``value_scale`` (the loop sets ``1 / (1 - discount)``).
        particle_width: the particle encoder's width; 0 for the summary alone.
    """

    def __init__(
        self, n_actions: int, hidden: tuple[int, ...] = (128, 128), value_scale: float = 1.0, particle_width: int = 0
    ):
        super().__init__()
        if not isinstance(n_actions, int) or n_actions < 2:
            raise ValueError(f"PolicyValueNet.n_actions must be an integer >= 2, got {n_actions!r}")
        if not hidden or any(not isinstance(h, int) or h < 1 for h in hidden):
            raise ValueError(f"PolicyValueNet.hidden must be positive integers, got {hidden!r}")
        if not (isinstance(value_scale, (int, float)) and math.isfinite(value_scale) and value_scale > 0):
            raise ValueError(f"PolicyValueNet.value_scale must be a number > 0, got {value_scale!r}")
        if not isinstance(particle_width, int) or isinstance(particle_width, bool) or not 0 <= particle_width <= 4096:
            raise ValueError(f"PolicyValueNet.particle_width must be an integer in [0, 4096], got {particle_width!r}")
        self.n_actions, self.hidden, self.value_scale = n_actions, tuple(hidden), float(value_scale)
        self.particle_width = particle_width
        if particle_width:
            self.particle_encoder = nn.Sequential(
                nn.Linear(4, particle_width), nn.ReLU(), nn.Linear(particle_width, particle_width), nn.ReLU()
            )
        layers: list[nn.Module] = []
        width = len(SUMMARY_NAMES) + particle_width
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.body = nn.Sequential(*layers)
        self.policy_head = nn.Linear(width, n_actions)
        self.value_head = nn.Linear(width, 1)

    def forward(
        self, summary: torch.Tensor, points: torch.Tensor | None = None, weights: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``summary [R, 14]`` (and, with a particle encoder, ``points [R, m, 4]`` with their
        weights ``[R, m]``, ``None`` for equal ones) -> ``(logits over relative headings [R, A],
        value [R])``."""
        x = summary
        if self.particle_width:
            if points is None:
                raise ValueError("PolicyValueNet: a network with a particle encoder needs the points")
            encoded = self.particle_encoder(points)
            pooled = encoded.mean(-2) if weights is None else (encoded * weights[..., None]).sum(-2)
            x = torch.cat((summary, pooled), -1)
        x = self.body(x)
        return self.policy_head(x), self.value_head(x)[..., 0] * self.value_scale

    def inputs(
        self, particles: torch.Tensor, weights: torch.Tensor | None, seeker: torch.Tensor, config: EnvConfig
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """``forward``'s inputs from beliefs ``particles [R, n, 4]``, ``weights [R, n] | None``,
        ``seeker [R, 3]``."""
        summary = belief_summary(particles, weights, seeker, config)
        if not self.particle_width:
            return summary, None, None
        return summary, particle_points(particles, seeker, config), weights

    def evaluate(
        self, particles: torch.Tensor, weights: torch.Tensor | None, seeker: torch.Tensor, config: EnvConfig
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits over the env's actions and the value of beliefs ``particles [R, n, 4]``,
        ``weights [R, n] | None``, ``seeker [R, 3]`` (no gradient)."""
        with torch.no_grad():
            logits, value = self(*self.inputs(particles, weights, seeker, config))
            return to_absolute(logits, seeker), value


def save_network(path: str | Path, net: PolicyValueNet, config: EnvConfig, info: dict[str, Any]) -> Path:
    """Write ``net`` to ``path`` atomically with what it was made for (``info``: the loop's
    provenance, e.g. its settings and round)."""
    from bearingrl.files import atomic_torch_save

    payload = {
        "format": NETWORK_FORMAT,
        "n_actions": net.n_actions,
        "hidden": list(net.hidden),
        "value_scale": net.value_scale,
        "particle_width": net.particle_width,
        "domain_size_m": float(config.domain_size_m),
        "weights": net.state_dict(),
        "info": info,
    }
    return atomic_torch_save(payload, path)


def load_network(path: str | Path, n_actions: int | None = None) -> tuple[PolicyValueNet, dict[str, Any]]:
    """``(network, payload)`` from a ``save_network`` file; ``ValueError`` naming the file when
    it is missing, not such a file, or made for another number of actions than ``n_actions``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"net={str(path)!r}: no such file (a policy-value network written by bearingrl expert-iteration)"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated, or not a torch file
        raise ValueError(f"net={str(path)!r} is not a readable network file ({type(err).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != NETWORK_FORMAT:
        raise ValueError(f"net={str(path)!r} is not a policy-value network ({NETWORK_FORMAT})")
    if n_actions is not None and payload["n_actions"] != n_actions:
        raise ValueError(
            f"net={str(path)!r} scores {payload['n_actions']} actions, the env has {n_actions} (n_headings + 1)"
        )
    return network_from_payload(payload), payload


def network_file(path: str | Path, n_actions: int) -> tuple[PolicyValueNet, str]:
    """``(network, the first 12 hex digits of the file's SHA-256)`` of a ``save_network`` file, as
    the planners that read one name it (``load_network``'s checks)."""
    from bearingrl.files import sha256_file

    return load_network(path, n_actions)[0], sha256_file(path)[:12]


def network_from_payload(payload: dict[str, Any]) -> PolicyValueNet:
    """The network a ``save_network`` payload (a file's contents, as ``torch.load`` reads it) holds."""
    net = PolicyValueNet(
        payload["n_actions"], tuple(payload["hidden"]), payload["value_scale"], payload["particle_width"]
    )
    net.load_state_dict(payload["weights"])
    return net.eval()


class NetworkPolicy(TensorDictModuleBase):
    """The policy-value network alone as a policy (planner ``pvnet``): the argmax of its logits.

    Args:
        config: the env's config (discrete actions).
        file: a ``save_network`` file.
        seed: unused (the policy is deterministic); kept for the planners' interface.

    Reads ``("state", ...)`` (``RadiolocationEnv(emit_state=True)``) and writes ``"action"``
    (``int64 [*B]``) and ``"action_value"`` (the logits ``[*B, A]``, so a shield picks the
    network's best safe action).
    """

    def __init__(self, config: EnvConfig | None = None, file: str = "", seed: int = 0, device: str = "cpu"):
        super().__init__()
        self.config = cfg = config if config is not None else EnvConfig()
        if cfg.action_space != "discrete":
            raise ValueError(f"pvnet acts on discrete actions, got action_space={cfg.action_space!r}")
        if cfg.n_emitters > 1:
            raise ValueError(f"pvnet reads one belief; the env has n_emitters={cfg.n_emitters}")
        self.n_actions = discrete_directions(cfg.n_headings).shape[0]
        self.file = str(file)
        self.net, self.digest = network_file(self.file, self.n_actions)
        self.in_keys = list(STATE_KEYS)
        self.out_keys = ["action", "action_value"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        particles, weights, seeker = read_belief_state(tensordict, "pvnet")
        batch_shape = weights.shape[:-1]
        n = weights.shape[-1]
        logits, _ = self.net.evaluate(
            particles.reshape(-1, n, 4), weights.reshape(-1, n), seeker.reshape(-1, 3), self.config
        )
        tensordict.set("action", logits.argmax(-1).reshape(batch_shape))
        tensordict.set("action_value", logits.reshape(*batch_shape, -1))
        return tensordict

    def __repr__(self) -> str:
        return f"NetworkPolicy(file={self.file!r}, sha256={self.digest})"


__all__ = [
    "NETWORK_FORMAT",
    "NetworkPolicy",
    "PolicyValueNet",
    "SUMMARY_NAMES",
    "belief_summary",
    "heading_index",
    "load_network",
    "network_file",
    "network_from_payload",
    "particle_points",
    "save_network",
    "to_absolute",
    "to_relative",
]
