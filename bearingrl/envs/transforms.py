"""Reward shaping as TorchRL transforms (the reward terms: docs/model.md, section 5).

Every transform here rebuilds ``"reward"`` from the three terms the env writes at every step,
``("reward_terms", "entropy" | "tracking" | "collision")`` (each ``[*B, 1]`` in [0, 1]):

- ``entropy`` is ``H_n = 1 - H(b) / log M`` (1 = all belief mass in one bin);
- ``tracking`` is ``E_n = 1 - |E[b] - theta| / (L sqrt 2)`` -- **privileged**: it uses the true
  target, which a deployed seeker does not know;
- ``collision`` is ``C = 1 - (belief mass within d of the seeker)``.

None of them needs the particles, so they work on any batch size, under ``SerialEnv`` and
``ParallelEnv``, and with partial resets. Training code composes them as
``Compose(KeepRawReward(), make_reward_transform(name, **params))`` so that the seed's eq. 10
objective stays available under ``"reward_raw"`` whatever reward the agent learns from.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Compose, Transform

from bearingrl._compat import Composite, Unbounded

TERM_NAMES = ("entropy", "tracking", "collision")
TERM_KEYS = tuple(("reward_terms", name) for name in TERM_NAMES)


def read_terms(td: TensorDictBase, who: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(H_n, E_n, C)``, each ``[*B, 1]``, from a TensorDict holding the ``reward_terms`` keys."""
    terms = tuple(td.get(key, None) for key in TERM_KEYS)
    if any(t is None for t in terms):
        raise KeyError(
            f"{who} needs the keys {list(TERM_KEYS)}, written by RadiolocationEnv at reset and step; "
            f"the TensorDict has {sorted(str(k) for k in td.keys(True, True))}"
        )
    return terms  # type: ignore[return-value]


def _declare_reward(reward_spec: Composite) -> Composite:
    shape = reward_spec.shape
    reward_spec["reward"] = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=reward_spec.device)
    return reward_spec


class _RewardRewrite(Transform):
    """A transform that writes a new ``"reward"`` at each step and nothing at reset."""

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        return _declare_reward(reward_spec)


class _RewardFromTerms(_RewardRewrite):
    """Replace ``"reward"`` by a function of the next state's reward terms (stateless)."""

    def __init__(self) -> None:
        super().__init__(in_keys=list(TERM_KEYS), out_keys=["reward"])

    def reward_from_terms(self, entropy: torch.Tensor, tracking: torch.Tensor, collision: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        terms = read_terms(next_tensordict, type(self).__name__)
        next_tensordict.set("reward", self.reward_from_terms(*terms))
        return next_tensordict


class WeightedReward(_RewardFromTerms):
    """Eq. 10 with any weights: ``r = l1 H_n + l2 E_n + l3 C``.

    With the env's own lambdas it reproduces the env's reward exactly. ``l2 != 0`` uses the
    privileged tracking term.
    """

    def __init__(self, l1: float = 1.0, l2: float = 1.0, l3: float = 1.0) -> None:
        super().__init__()
        self.l1, self.l2, self.l3 = float(l1), float(l2), float(l3)

    def reward_from_terms(self, entropy, tracking, collision):
        return self.l1 * entropy + self.l2 * tracking + self.l3 * collision

    def __repr__(self) -> str:
        return f"{type(self).__name__}(l1={self.l1}, l2={self.l2}, l3={self.l3})"


class BeliefOnlyReward(WeightedReward):
    """Eq. 10 without the privileged tracking term: ``r = l1 H_n + l3 C``.

    Everything it uses is computable on board from the belief, so a policy trained on it
    could be trained on a real seeker.
    """

    def __init__(self, l1: float = 1.0, l3: float = 1.0) -> None:
        super().__init__(l1=l1, l2=0.0, l3=l3)

    def reward_from_terms(self, entropy, tracking, collision):
        # Not ``0 * tracking``: that would still propagate a NaN from the privileged term.
        return self.l1 * entropy + self.l3 * collision

    def __repr__(self) -> str:
        return f"{type(self).__name__}(l1={self.l1}, l3={self.l3})"


class EntropyCollisionCost(_RewardFromTerms):
    """The cost of later work on this problem, as a reward: ``r = -(H + lam * C_frac)``.

    ``H = 1 - H_n`` is the normalised belief entropy ``H(b) / log M`` (1 = uniform belief) and
    ``C_frac = 1 - C`` the belief mass within ``d`` of the seeker. ``r`` lies in
    ``[-(1 + lam), 0]`` and uses no privileged information.
    """

    def __init__(self, lam: float = 1.0) -> None:
        super().__init__()
        self.lam = float(lam)

    def reward_from_terms(self, entropy, tracking, collision):
        return -((1.0 - entropy) + self.lam * (1.0 - collision))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(lam={self.lam})"


class LinearPotential:
    """``phi(s) = w_H H_n + w_E E_n + w_C C`` from the terms of ``s`` (picklable, so it
    travels to ``ParallelEnv`` workers). ``[*B, 1]`` out."""

    def __init__(self, entropy: float = 1.0, tracking: float = 0.0, collision: float = 0.0) -> None:
        self.weights = (float(entropy), float(tracking), float(collision))

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        terms = read_terms(td, "LinearPotential")
        out = torch.zeros_like(terms[0])
        for w, term in zip(self.weights, terms):
            if w != 0.0:  # skip, rather than multiply by 0, so a NaN in an unused term stays out
                out = out + w * term
        return out

    def __repr__(self) -> str:
        w = self.weights
        return f"LinearPotential(entropy={w[0]}, tracking={w[1]}, collision={w[2]})"


class PotentialShaping(_RewardRewrite):
    """Potential-based shaping (Ng, Harada and Russell, 1999): ``r' = r + gamma phi(s') - phi(s)``.

    ``phi`` maps a TensorDict holding the ``reward_terms`` keys of a state to ``[*B, 1]``
    (e.g. ``LinearPotential(entropy=1)``); ``gamma`` must be the learner's discount for the
    optimal policy to be unchanged. ``phi(s')`` is taken as 0 when ``s'`` is terminal
    (``terminated``), but not on truncation, where the learner bootstraps.

    Stateless: ``phi(s)`` is read from the root TensorDict of the step (the state the action was
    taken in), not remembered from the previous call, so envs that were just reset (a
    ``"_reset"`` mask, ``step_and_maybe_reset``) use their fresh initial state.
    """

    def __init__(self, phi: Callable[[TensorDictBase], torch.Tensor] | None = None, gamma: float = 0.99) -> None:
        super().__init__(in_keys=[*TERM_KEYS, "reward"], out_keys=["reward"])
        if not 0.0 <= float(gamma) <= 1.0:
            raise ValueError(f"PotentialShaping.gamma must be in [0, 1], got {gamma!r}")
        self.phi = phi if phi is not None else LinearPotential()
        self.gamma = float(gamma)

    def shaping(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> torch.Tensor:
        """``gamma phi(s') - phi(s)``, ``[*B, 1]``."""
        phi_next = self.phi(next_tensordict)
        terminated = next_tensordict.get("terminated", None)
        if terminated is not None:
            phi_next = torch.where(terminated.reshape(phi_next.shape), torch.zeros_like(phi_next), phi_next)
        return self.gamma * phi_next - self.phi(tensordict)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("reward", next_tensordict.get("reward") + self.shaping(tensordict, next_tensordict))
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "PotentialShaping needs the states before and after a step; use it inside a TransformedEnv "
            "(its _step reads phi(s) from the root TensorDict)"
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(phi={self.phi!r}, gamma={self.gamma})"


class AffineReward(_RewardRewrite):
    """``r' = (r - loc) * scale`` on ``"reward"``, whatever shaping came before it.

    Eq. 10 pays about 2.5 per step whatever the action (each term is in [0, 1]), so with
    ``gamma = 0.99`` every Q-value is about 250 while the differences between actions are a few
    tenths per step; centring (``loc``) and scaling the reward keeps the regression targets
    O(1). An affine change of the reward changes the optimal policy only through episode
    length, which is fixed here (``env.horizon`` steps, no termination), so the optimal policy
    is unchanged. ``"reward_raw"`` (``KeepRawReward``) is not touched.
    """

    def __init__(self, loc: float = 0.0, scale: float = 1.0) -> None:
        super().__init__(in_keys=["reward"], out_keys=["reward"])
        loc, scale = float(loc), float(scale)
        if not math.isfinite(loc):
            raise ValueError(f"AffineReward.loc must be a finite number, got {loc!r}")
        if not math.isfinite(scale) or scale <= 0:
            raise ValueError(f"AffineReward.scale must be a finite number > 0, got {scale!r}")
        self.loc, self.scale = loc, scale

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("reward", (next_tensordict.get("reward") - self.loc) * self.scale)
        return next_tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}(loc={self.loc}, scale={self.scale})"


class KeepRawReward(Transform):
    """Write the seed's eq. 10 objective ``l1 H_n + l2 E_n + l3 C`` under ``"reward_raw"``.

    Computed from the reward terms (default lambdas 1, 1, 1, the seed's objective), so it does
    not matter where in a ``Compose`` it sits or what shaping follows: evaluation and logging
    can always report the un-shaped objective. ``"reward_raw"`` is declared as an observation
    entry ``[*B, 1]`` (so it is carried like one) and is 0 at reset.
    """

    def __init__(self, l1: float = 1.0, l2: float = 1.0, l3: float = 1.0, out_key: str = "reward_raw") -> None:
        super().__init__(in_keys=list(TERM_KEYS), out_keys=[out_key])
        self.l1, self.l2, self.l3 = float(l1), float(l2), float(l3)
        self.out_key = out_key

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        h, e, c = read_terms(next_tensordict, type(self).__name__)
        next_tensordict.set(self.out_key, self.l1 * h + self.l2 * e + self.l3 * c)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        h = read_terms(tensordict_reset, type(self).__name__)[0]
        tensordict_reset.set(self.out_key, torch.zeros_like(h))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = observation_spec.shape
        observation_spec[self.out_key] = Unbounded(
            shape=(*shape, 1), dtype=torch.float32, device=observation_spec.device
        )
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(l1={self.l1}, l2={self.l2}, l3={self.l3}, out_key={self.out_key!r})"


# --------------------------------------------------------------------------- factory


def _potential(
    gamma: float = 0.99,
    phi: Mapping[str, float] | Sequence[float] | None = None,
    base: str = "none",
    base_params: Mapping[str, object] | None = None,
) -> Transform:
    """``PotentialShaping`` with a linear potential over the terms, optionally on top of
    another reward (``base``, built by ``make_reward_transform(base, **base_params)``)."""
    if phi is None:
        weights = {"entropy": 1.0}
    elif isinstance(phi, Mapping):
        weights = dict(phi)
        unknown = sorted(set(weights) - set(TERM_NAMES))
        if unknown:
            raise ValueError(f"potential: unknown phi term(s) {unknown}; valid terms: {list(TERM_NAMES)}")
    else:
        if len(phi) != 3:
            raise ValueError(f"potential: phi must map term names to weights or list 3 weights, got {phi!r}")
        weights = dict(zip(TERM_NAMES, phi))
    shaping = PotentialShaping(LinearPotential(**weights), gamma=gamma)
    if base == "none":
        return shaping
    if base == "potential":
        raise ValueError("potential: base must be a reward, not another potential")
    return Compose(make_reward_transform(base, **dict(base_params or {})), shaping)


def _identity() -> Transform:
    """No shaping: the env's reward (eq. 10 with the config's lambdas)."""
    return Compose()


REWARD_TRANSFORMS: dict[str, Callable[..., Transform]] = {
    "none": _identity,
    "weighted": WeightedReward,
    "entropy_collision": EntropyCollisionCost,
    "belief_only": BeliefOnlyReward,
    "potential": _potential,
}


def make_reward_transform(name: str, **params) -> Transform:
    """The reward transform called ``name`` with its parameters (from a training config).

    Names and parameters: ``"none"`` (); ``"weighted"`` (``l1, l2, l3``);
    ``"entropy_collision"`` (``lam``); ``"belief_only"`` (``l1, l3``); ``"potential"``
    (``gamma``, ``phi`` = ``{"entropy": w, "tracking": w, "collision": w}`` or 3 weights,
    ``base`` = another name, ``base_params``). Unknown names or parameters raise ``ValueError``
    listing the valid ones.
    """
    if name not in REWARD_TRANSFORMS:
        raise ValueError(f"unknown reward transform {name!r}; valid names: {list(REWARD_TRANSFORMS)}")
    factory = REWARD_TRANSFORMS[name]
    valid = [p for p in inspect.signature(factory).parameters]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(f"reward transform {name!r}: unknown parameter(s) {unknown}; valid parameters: {valid}")
    return factory(**params)


__all__ = [
    "AffineReward",
    "BeliefOnlyReward",
    "EntropyCollisionCost",
    "KeepRawReward",
    "LinearPotential",
    "PotentialShaping",
    "REWARD_TRANSFORMS",
    "TERM_KEYS",
    "WeightedReward",
    "make_reward_transform",
    "read_terms",
]
