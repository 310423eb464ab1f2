"""Networks built from an env's observation spec: Q-networks, deterministic actors, critics.

Every network reads an optional *grid* key (the belief histogram ``[*, m, m]``, or
``[*, K, m, m]`` with frame stacking) and any number of flat *vector* keys (``[*, D_i]``,
e.g. the seeker pose and belief features, or gymnasium's ``"observation"``). The grid goes
through an encoder (an MLP on the flattened grid, or a small CNN; a particle set ``[*, M, D]``
goes through a DeepSets encoder), the result is joined with
the vectors (and the action, for critics) and an MLP head produces the output.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from bearingrl.validation import check, check_choice, check_positive_ints, is_int

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}
GRID_ENCODERS = ("mlp", "cnn", "set", "none")  # "set": a particle set; "none": the vector keys only


@dataclass
class ModelConfig:
    """Network shapes. The grid encoder applies only to tasks with a belief grid;
    ``grid_encoder="none"`` drops the grid (the network reads only the vector keys, e.g. the
    seeker pose and ``"belief_features"``), which makes each update many times cheaper."""

    grid_encoder: str = "cnn"  # "mlp" (flattened grid) | "cnn" | "set" (DeepSets) | "none" (no grid input)
    grid_hidden: list[int] = field(default_factory=lambda: [256])  # MLP encoder layers
    cnn_channels: list[int] = field(default_factory=lambda: [16, 32])  # one 3x3 conv (stride 2) each
    set_hidden: list[int] = field(default_factory=lambda: [32, 32])  # DeepSets per-element layers
    embedding_dim: int = 128  # size of the grid embedding
    hidden: list[int] = field(default_factory=lambda: [256, 256])  # head layers
    activation: str = "relu"
    extra_keys: list[str] = field(default_factory=list)  # more flat observation keys to read

    def __post_init__(self) -> None:
        check_choice("ModelConfig.grid_encoder", self.grid_encoder, GRID_ENCODERS)
        check_choice("ModelConfig.activation", self.activation, sorted(ACTIVATIONS))
        for name in ("grid_hidden", "cnn_channels", "set_hidden", "hidden"):
            check_positive_ints(f"ModelConfig.{name}", getattr(self, name))
        d = self.embedding_dim
        check(is_int(d) and d >= 1, "ModelConfig.embedding_dim", "a positive integer", d)
        keys = self.extra_keys
        ok = isinstance(keys, list) and all(isinstance(k, str) for k in keys)
        check(ok, "ModelConfig.extra_keys", "a list of key names", keys)


@dataclass(frozen=True)
class ObservationLayout:
    """Which keys a network reads and their per-sample shapes (from the unbatched spec)."""

    grid_key: str | None
    grid_shape: tuple[int, ...] | None  # (m, m) or (K, m, m)
    vector_keys: tuple[str, ...]
    vector_dims: tuple[int, ...]

    @property
    def in_keys(self) -> list[str]:
        return ([self.grid_key] if self.grid_key else []) + list(self.vector_keys)

    @classmethod
    def from_spec(cls, observation_spec, grid_key: str | None, vector_keys: list[str]) -> ObservationLayout:
        """``observation_spec`` is the env's *unbatched* observation spec."""
        missing = [
            k for k in ([grid_key] if grid_key else []) + list(vector_keys) if k not in observation_spec.keys(True)
        ]
        if missing:
            raise ValueError(
                f"observation keys {missing} not in the env's spec; it has {list(observation_spec.keys(True, True))}"
            )
        grid_shape = tuple(observation_spec[grid_key].shape) if grid_key else None
        dims = []
        for key in vector_keys:
            shape = observation_spec[key].shape
            if len(shape) != 1:
                raise ValueError(f"vector observation {key!r} must be flat ([D]), its spec shape is {list(shape)}")
            dims.append(int(shape[0]))
        return cls(grid_key, grid_shape, tuple(vector_keys), tuple(dims))


def mlp(in_features: int, hidden: list[int], out_features: int, activation: type[nn.Module]) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = in_features
    for h in hidden:
        layers += [nn.Linear(width, h), activation()]
        width = h
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


class SetEncoder(nn.Module):
    """DeepSets: ``[S, M, D] -> [S, embedding_dim]``, invariant to the order of the M elements.

    Each element goes through the same MLP (the ``set_hidden`` layers, each with its
    activation); the mean and the max over elements, side by side, go through one linear layer
    to ``embedding_dim``. The per-element layers are kept narrow: they run M times per sample."""

    def __init__(self, set_shape: tuple[int, ...], cfg: ModelConfig):
        super().__init__()
        if len(set_shape) != 2:
            raise ValueError(f"model.grid_encoder='set' needs a set input [M, D], got shape {list(set_shape)}")
        act = ACTIVATIONS[cfg.activation]
        self.in_shape = tuple(set_shape)
        *inner, width = cfg.set_hidden
        self.phi = nn.Sequential(mlp(set_shape[1], inner, width, act), act())
        self.rho = nn.Sequential(nn.Linear(2 * width, cfg.embedding_dim), act())

    def forward(self, elements: torch.Tensor) -> torch.Tensor:
        h = self.phi(elements.reshape(-1, *self.in_shape).to(torch.float32))  # [S, M, width]
        return self.rho(torch.cat((h.mean(-2), h.amax(-2)), dim=-1))


class GridEncoder(nn.Module):
    """``[S, C, m, m] -> [S, embedding_dim]``: an MLP on the flattened grid or a small CNN."""

    def __init__(self, grid_shape: tuple[int, ...], cfg: ModelConfig):
        super().__init__()
        if len(grid_shape) not in (2, 3):
            raise ValueError(f"a grid encoder needs a grid [m, m] or [K, m, m], got shape {list(grid_shape)}")
        channels, m1, m2 = (1, *grid_shape) if len(grid_shape) == 2 else grid_shape
        act = ACTIVATIONS[cfg.activation]
        if cfg.grid_encoder == "mlp":
            self.body = nn.Sequential(
                nn.Flatten(), mlp(channels * m1 * m2, cfg.grid_hidden, cfg.embedding_dim, act), act()
            )
        else:
            convs: list[nn.Module] = []
            width = channels
            for c in cfg.cnn_channels:
                convs += [nn.Conv2d(width, c, kernel_size=3, stride=2, padding=1), act()]
                width = c
            convs.append(nn.Flatten())
            with torch.no_grad():
                flat = nn.Sequential(*convs)(torch.zeros(1, channels, m1, m2)).shape[-1]
            self.body = nn.Sequential(*convs, nn.Linear(flat, cfg.embedding_dim), act())
        self.in_shape = (channels, m1, m2)

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        return self.body(grid.reshape(-1, *self.in_shape))


class ObservationNet(nn.Module):
    """The network for all three algorithms: ``forward(grid?, *vectors, action?) -> [*, out]``.

    Inputs arrive in ``layout.in_keys`` order, followed by the action for critics
    (``action_dim > 0``). Leading batch dims are arbitrary and shared by all inputs.
    """

    def __init__(self, layout: ObservationLayout, out_features: int, cfg: ModelConfig, action_dim: int = 0):
        super().__init__()
        act = ACTIVATIONS[cfg.activation]
        self.has_grid = layout.grid_shape is not None
        self.grid_ndim = len(layout.grid_shape) if self.has_grid else 0
        encoder = SetEncoder if cfg.grid_encoder == "set" else GridEncoder
        self.encoder = encoder(layout.grid_shape, cfg) if self.has_grid else None
        width = (cfg.embedding_dim if self.has_grid else 0) + sum(layout.vector_dims) + action_dim
        self.head = mlp(width, cfg.hidden, out_features, act)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        parts = list(inputs)
        if self.has_grid:
            grid = parts.pop(0)
            lead = grid.shape[: grid.dim() - self.grid_ndim]
            parts.insert(0, self.encoder(grid).reshape(*lead, -1))
        else:
            lead = parts[0].shape[:-1]
        x = torch.cat([p.reshape(*lead, -1).to(torch.float32) for p in parts], dim=-1)
        return self.head(x)


def make_qvalue_actor(layout: ObservationLayout, action_spec, cfg: ModelConfig, action_mask_key: str | None = None):
    """A ``QValueActor`` writing ``"action_value"`` and the greedy ``"action"`` (categorical);
    with ``action_mask_key`` the greedy action (and ``"chosen_action_value"``) is the best of
    the actions the mask allows."""
    from torchrl.modules import QValueActor

    n_actions = int(action_spec.space.n)
    net = ObservationNet(layout, n_actions, cfg)
    return QValueActor(
        net, in_keys=layout.in_keys, spec=action_spec, action_space="categorical", action_mask_key=action_mask_key
    )


def make_actor(layout: ObservationLayout, action_spec, cfg: ModelConfig):
    """Deterministic actor: ``ObservationNet`` then ``TanhModule`` onto the action bounds."""
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.modules import TanhModule

    net = ObservationNet(layout, int(action_spec.shape[-1]), cfg)
    return TensorDictSequential(
        TensorDictModule(net, in_keys=layout.in_keys, out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
    )


def make_critic(layout: ObservationLayout, action_spec, cfg: ModelConfig, mask_key: str | None = None):
    """State-action critic writing ``"state_action_value"``; with ``mask_key`` (the shield's
    project mode) it reads its action through the projection onto the safe set recorded there
    (``ProjectedAction``), so it values the action that runs."""
    from torchrl.modules import ValueOperator

    net = ObservationNet(layout, 1, cfg, action_dim=int(action_spec.shape[-1]))
    if mask_key is None:
        return ValueOperator(net, in_keys=[*layout.in_keys, "action"])
    return ValueOperator(ProjectedAction(net), in_keys=[*layout.in_keys, "action", mask_key])


class ProjectedAction(nn.Module):
    """A state-action network that reads its action through the shield's projection onto the
    safe set recorded in the last input (``bool [*, n_headings + 1]``), straight through: the
    network sees ``safe_projection(a)``, the gradient reaches ``a`` as if it saw ``a``."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        *observation, action, safe = inputs
        return self.net(*observation, projected_straight_through(action, safe))


def projected_straight_through(action: torch.Tensor, safe: torch.Tensor) -> torch.Tensor:
    """``safe_projection(action)`` onto the safe set ``safe`` (``bool [*, n_headings + 1]``)
    in value, ``action`` in gradient."""
    from bearingrl.envs.shield import safe_projection

    target = safe_projection(action.detach(), safe.to(torch.bool))
    return action + (target - action).detach()


def greedy_scores_input(layout: ObservationLayout, field: str, n_actions: int | None = None) -> tuple[int, int]:
    """Where ``"greedy_scores"`` (one score per discrete action, the mean over emitters) is among
    a network's inputs (``layout.in_keys``) and its width, for a prior read from it; ``ValueError``
    naming ``field`` when the network does not read it or (``n_actions`` given) reads another width."""
    from bearingrl.envs.features import GREEDY_SCORES_KEY

    keys = layout.in_keys
    if GREEDY_SCORES_KEY not in keys:
        raise ValueError(f"{field} > 0 reads greedy's scores: set task.features.greedy_scores: true (inputs: {keys})")
    width = layout.vector_dims[layout.vector_keys.index(GREEDY_SCORES_KEY)]
    if n_actions is not None and width != n_actions:
        raise ValueError(
            f"{field} > 0 reads one score per action ({n_actions}), got {width}: "
            "set task.features.greedy_scores_per_emitter: false"
        )
    return keys.index(GREEDY_SCORES_KEY), width


__all__ = [
    "ACTIVATIONS",
    "GridEncoder",
    "ModelConfig",
    "ObservationLayout",
    "ObservationNet",
    "ProjectedAction",
    "SetEncoder",
    "greedy_scores_input",
    "make_actor",
    "make_critic",
    "make_qvalue_actor",
    "mlp",
    "projected_straight_through",
]
