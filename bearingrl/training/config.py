"""Training configuration: one dataclass per concern, one ``TrainConfig`` per algorithm.

``load_train_config("td3", None, ["collector.total_frames=5000"])`` returns a validated
``TrainConfig`` (its ``algo`` section a ``TD3Config``) from the shipped
``bearingrl/configs/td3.yaml`` (the settings that learn) with the override applied; a config may
also be named (``"sanity/td3_pendulum"``) or given as a path. An unknown key anywhere raises
``ValueError`` listing the valid keys of its section, and an invalid value names the field and
its allowed range. Everything is checked before any env, network or logger is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bearingrl.algorithms.base import AlgorithmConfig
from bearingrl.algorithms.networks import ModelConfig
from bearingrl.algorithms.registry import ALGORITHMS, get_algorithm
from bearingrl.compose import COMMAND_LINE, Layer, merge, next_to, resolve, sources
from bearingrl.config import (
    LAMBDA_MAX,
    EnvConfig,
    config_layers,
    from_dict,
    parse_overrides,
    renamed_fields,
    to_dict,
)
from bearingrl.envs.features import MAX_PARTICLE_SET, FeaturesConfig
from bearingrl.envs.shield import SHIELD_MODES, ShieldConfig, check_shield
from bearingrl.training.constraint import ConstraintConfig
from bearingrl.validation import check, check_bool, check_choice, check_int, fail, is_int, is_number

RADIOLOCATION = "radiolocation"
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"  # the shipped configs (package data)
WANDB_MODES = ("offline", "online", "disabled")


def check_gymnasium_id(name: str) -> None:
    """``name`` must be an id already in gymnasium's registry, never the ``module:id`` form:
    that form imports ``module``, and a task name read from a config or a policy file must not
    choose code to run (a ``ValueError`` naming ``TaskConfig.name`` instead)."""
    import gymnasium

    if ":" in name:
        fail("TaskConfig.name", "'radiolocation' or a registered gymnasium id (the 'module:id' form, which "
             "imports a module, is refused)", name)  # fmt: skip
    if name not in gymnasium.envs.registry:
        close = sorted(k for k in gymnasium.envs.registry if k.split("-")[0].lower() == name.split("-")[0].lower())
        fail("TaskConfig.name", f"'radiolocation' or a registered gymnasium id{f' such as {close}' if close else ''}",
             name)  # fmt: skip


@dataclass
class TaskConfig:
    """What the agent is trained on: ``"radiolocation"`` (the belief MDP, configured by the
    top-level ``env`` section) or a gymnasium id such as ``"Pendulum-v1"`` (sanity checks)."""

    name: str = RADIOLOCATION
    num_envs: int = 16  # B: environments stepped together by the collector
    reward: str = "none"  # a reward-shaping name for bearingrl.envs.transforms.make_reward_transform
    reward_params: dict[str, Any] = field(default_factory=dict)
    # After the shaping, the agent learns from r' = (r - reward_loc) * reward_scale
    # (``AffineReward``); "reward_raw" (eq. 10) is kept unscaled for evaluation.
    reward_loc: float = 0.0
    reward_scale: float = 1.0
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    shield: ShieldConfig = field(default_factory=ShieldConfig)
    # a Lagrangian on the near-collision rate (bearingrl.training.constraint)
    constraint: ConstraintConfig = field(default_factory=ConstraintConfig)

    def __post_init__(self) -> None:
        name_ok = isinstance(self.name, str) and bool(self.name)
        check(name_ok, "TaskConfig.name", "'radiolocation' or a gymnasium id", self.name)
        check_int("TaskConfig.num_envs", self.num_envs, 1)
        check(isinstance(self.reward, str), "TaskConfig.reward", "a reward-shaping name", self.reward)
        check(isinstance(self.reward_params, dict), "TaskConfig.reward_params", "a mapping", self.reward_params)
        gym = self.name != RADIOLOCATION
        if gym:
            check_gymnasium_id(self.name)
        if gym and (self.reward != "none" or self.reward_params):
            fail("TaskConfig.reward", "'none' for gymnasium tasks", self.reward)
        # |r| <= 3 LAMBDA_MAX, so (r - loc) * scale stays finite in float32 within these ranges
        v = self.reward_loc
        allowed = f"in [-{LAMBDA_MAX:g}, {LAMBDA_MAX:g}]"
        check(is_number(v) and abs(v) <= LAMBDA_MAX, "TaskConfig.reward_loc", allowed, v)
        v = self.reward_scale
        check(is_number(v) and 1e-6 <= v <= 1e6, "TaskConfig.reward_scale", "in [1e-06, 1e+06]", v)
        if gym and (self.reward_loc != 0 or self.reward_scale != 1):
            pair = (self.reward_loc, self.reward_scale)
            fail("TaskConfig.reward_loc and reward_scale", "0 and 1 for gymnasium tasks", pair)

    @property
    def reward_options(self):
        """The four reward options as one ``RewardOptions`` (what the env's transforms take)."""
        from bearingrl.envs.make import RewardOptions

        return RewardOptions(self.reward, self.reward_params, self.reward_loc, self.reward_scale)


@dataclass
class CollectorConfig:
    total_frames: int = 500_000
    frames_per_batch: int = 1_024  # across all num_envs environments
    init_random_frames: int = 10_000  # uniformly random actions first (rounded up to a batch)
    learning_starts: int | None = None  # frames before the first update; None = init_random_frames

    def __post_init__(self) -> None:
        for name in ("total_frames", "frames_per_batch"):
            check_int(f"CollectorConfig.{name}", getattr(self, name), 1)
        check_int("CollectorConfig.init_random_frames", self.init_random_frames, 0)
        v = self.learning_starts
        check(v is None or (is_int(v) and v >= 0), "CollectorConfig.learning_starts", "null or an integer >= 0", v)


@dataclass
class BufferConfig:
    size: int = 100_000
    batch_size: int = 256
    prioritized: bool = False  # needs torchrl's compiled extension
    alpha: float = 0.6
    beta: float = 0.4
    in_checkpoint: bool = True  # store the buffer in checkpoints (exact resume)

    def __post_init__(self) -> None:
        for name in ("size", "batch_size"):
            check_int(f"BufferConfig.{name}", getattr(self, name), 1)
        for name in ("prioritized", "in_checkpoint"):
            check_bool(f"BufferConfig.{name}", getattr(self, name))
        for name in ("alpha", "beta"):
            v = getattr(self, name)
            check(is_number(v) and 0 <= v <= 1, f"BufferConfig.{name}", "in [0, 1]", v)


@dataclass
class UpdateConfig:
    utd_ratio: float = 1.0  # gradient updates per collected frame

    def __post_init__(self) -> None:
        v = self.utd_ratio
        check(is_number(v) and 0 < v <= 64, "UpdateConfig.utd_ratio", "in (0, 64]", v)


@dataclass
class EvalConfig:
    interval_frames: int = 20_000  # 0 = only at the end
    episodes: int = 16  # radiolocation: one batched env of this size; gym: sequential episodes
    seed_offset: int = 1_000  # the evaluation env is seeded seed + seed_offset, every time
    max_steps: int = 1_000  # per gym episode (radiolocation episodes last env.horizon steps)
    burn_in_steps: int = 20  # tracking error is also reported after this many steps (docs/model.md, section 5)

    def __post_init__(self) -> None:
        check_int("EvalConfig.interval_frames", self.interval_frames, 0)
        for name in ("episodes", "max_steps"):
            check_int(f"EvalConfig.{name}", getattr(self, name), 1)
        for name in ("seed_offset", "burn_in_steps"):
            check_int(f"EvalConfig.{name}", getattr(self, name), 0)


@dataclass
class LoggerConfig:
    csv: bool = True
    wandb_mode: str = "offline"  # "offline" | "online" | "disabled"; `--wandb` overrides it
    project: str = "bearingrl"
    group: str | None = None
    progress_bar: bool = True

    def __post_init__(self) -> None:
        check_choice("LoggerConfig.wandb_mode", self.wandb_mode, WANDB_MODES)


@dataclass
class CheckpointConfig:
    interval_frames: int = 50_000  # 0 = only at the end
    keep: int = 3  # most recent checkpoints kept (plus latest.pt)

    def __post_init__(self) -> None:
        check_int("CheckpointConfig.interval_frames", self.interval_frames, 0)
        check_int("CheckpointConfig.keep", self.keep, 1)


RUN_NAME_RULE = "null or a plain name (no '/' or '\\', not '.' or '..', at most 200 characters)"


def is_run_name(name: Any) -> bool:
    """``None`` or a plain folder name: ``run_dir/name`` can never leave ``run_dir``."""
    if name is None:
        return True
    bad = not isinstance(name, str) or not name.strip() or name in (".", "..") or len(name) > 200
    return not bad and not any(c in name for c in "/\\\0")


def _is_device(device: Any) -> bool:
    if not isinstance(device, str):
        return False
    import torch

    try:
        torch.device(device)
    except (RuntimeError, ValueError):
        return False
    return True


@dataclass
class TrainConfig:
    """Everything a training run needs; the resolved copy is saved with the run and its checkpoints.

    ``algorithm`` names a learner of ``bearingrl.algorithms.registry.ALGORITHMS``; ``algo`` holds
    its hyper-parameters (that learner's ``config_class``; its defaults when not given).
    """

    algorithm: str = "dqn"
    seed: int = 0
    threads: int = 1  # torch intra-op threads (one is often fastest on small shared CPUs)
    device: str = "cpu"
    run_dir: str = "runs"  # runs are written to run_dir/name
    name: str | None = None  # None = <algorithm>_<task>_s<seed>_<timestamp>
    env: EnvConfig = field(default_factory=EnvConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    update: UpdateConfig = field(default_factory=UpdateConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    algo: AlgorithmConfig | None = None

    def __post_init__(self) -> None:
        check_choice("TrainConfig.algorithm", self.algorithm, sorted(ALGORITHMS))
        config_class = ALGORITHMS[self.algorithm].config_class
        if self.algo is None:
            self.algo = config_class()
        check(isinstance(self.algo, config_class), "TrainConfig.algo", f"a {config_class.__name__}", self.algo)
        check_int("TrainConfig.seed", self.seed, 0)
        check_int("TrainConfig.threads", self.threads, 1)
        check(is_run_name(self.name), "TrainConfig.name", RUN_NAME_RULE, self.name)
        run_dir = self.run_dir
        check(isinstance(run_dir, str) and bool(run_dir), "TrainConfig.run_dir", "a folder path", run_dir)
        check(_is_device(self.device), "TrainConfig.device", "a torch device such as cpu, cuda or cuda:0", self.device)
        size, batch = self.buffer.size, self.buffer.batch_size
        check(batch <= size, "BufferConfig.batch_size", f"at most buffer.size={size}", batch)
        b, frames = self.task.num_envs, self.collector.frames_per_batch
        check(frames % b == 0, "CollectorConfig.frames_per_batch", f"a multiple of task.num_envs={b}", frames)


def train_config_from_dict(algorithm: str, data: dict[str, Any]) -> TrainConfig:
    """Validate a nested dict into a ``TrainConfig`` for ``algorithm`` (its ``algo`` section
    becomes that algorithm's ``config_class``)."""
    learner = get_algorithm(algorithm)
    data = dict(data)
    given = data.get("algorithm", algorithm)
    if given != algorithm:
        raise ValueError(f"this config is for algorithm {given!r}, not {algorithm!r}")
    data["algorithm"] = algorithm
    env = data.get("env")
    if env is None or isinstance(env, dict):  # the action space follows the algorithm unless given
        data["env"] = {"action_space": learner.action_space, **(env or {})}
    algo = data.get("algo")
    if algo is not None and not isinstance(algo, dict):
        raise ValueError(f"{algorithm} config.algo must be a mapping, got {algo!r}")
    data["algo"] = from_dict(learner.config_class, algo, where=f"{algorithm} config.algo")
    cfg = from_dict(TrainConfig, data, where=f"{algorithm} config")
    check_compatible(cfg)
    return cfg


def shipped_config_names() -> list[str]:
    """The configs shipped in ``bearingrl/configs`` by name: ``"dqn"``, ``"sanity/dqn_cartpole"``, ..."""
    names = (p.relative_to(CONFIG_DIR).with_suffix("").as_posix() for p in CONFIG_DIR.rglob("*.yaml"))
    # sweep and recipe files are not training configs
    return sorted(n for n in names if not n.startswith(("sweeps/", "recipes/")))


def resolve_config(config: str | Path | None, algorithm: str) -> Path:
    """The YAML file meant by ``config``: an existing file (from any folder), else a shipped
    config by name (``"td3"``, ``"sanity/td3_pendulum"``, with or without ``.yaml``); ``None``
    is the algorithm's shipped config (``bearingrl/configs/<algorithm>.yaml``).
    ``FileNotFoundError`` listing the shipped names otherwise."""
    if config is None:
        config = algorithm
    elif Path(config).is_file():
        return Path(config)
    name, shipped = str(config).removesuffix(".yaml"), shipped_config_names()
    if name in shipped:
        return CONFIG_DIR / f"{name}.yaml"
    raise FileNotFoundError(f"config {str(config)!r} is neither a file nor a shipped config; shipped: {shipped}")


def config_label(path: Path) -> str:
    """A config file as the sources name it: a shipped one by its name, any other by its path."""
    try:
        return Path(path).resolve().relative_to(CONFIG_DIR.resolve()).with_suffix("").as_posix()
    except ValueError:
        return Path(path).as_posix()


def find_base(name: str, including: Path) -> Path:
    """The file a ``base:`` entry names: a file next to the including one, else a shipped
    config by name (as ``--config`` takes them)."""
    try:
        return next_to(including)(name)
    except FileNotFoundError:
        pass
    try:
        return resolve_config(name, "")
    except FileNotFoundError as err:
        raise FileNotFoundError(f"{config_label(including)}: base {name!r}: {err}") from None


def train_config_layers(
    algorithm: str, config: str | Path | None = None, overrides: list[str] | None = None
) -> list[Layer]:
    """The layers ``load_train_config`` merges: the config file's bases, the file, the command line."""
    get_algorithm(algorithm)  # an unknown name fails before any file is looked for
    layers = config_layers(resolve_config(config, algorithm), overrides, find_base, config_label)
    # a field's older name (``ShieldConfig``'s ``safe_distance_m``) under its new one in every
    # layer, so that a file of either age merges with the shipped ones
    return [Layer(layer.source, renamed_fields(TrainConfig, layer.data, layer.source)) for layer in layers]


def load_train_config_sources(
    algorithm: str, config: str | Path | None = None, overrides: list[str] | None = None
) -> tuple[TrainConfig, dict[str, str]]:
    """``load_train_config`` and where each value came from (dotted key -> ``base dqn``,
    ``file dqn_entropy_shield``, ``command line``; keys no layer sets are the defaults)."""
    layers = train_config_layers(algorithm, config, overrides)
    return train_config_from_dict(algorithm, resolve(layers)), sources(layers)


def load_train_config(
    algorithm: str, config: str | Path | None = None, overrides: list[str] | None = None
) -> TrainConfig:
    """A YAML config (a path or a shipped name, see ``resolve_config``; default: the shipped
    ``bearingrl/configs/<algorithm>.yaml``, the settings that learn) + dotted ``key=value``
    overrides -> a validated ``TrainConfig``. Keys the file leaves out keep the dataclass
    defaults (``train_config_from_dict(algorithm, {})`` is those defaults alone)."""
    return load_train_config_sources(algorithm, config, overrides)[0]


GREEDY_PRIORS = ("greedy_prior_scale", "greedy_prior_speed")  # algo fields whose prior reads greedy's scores


def check_compatible(cfg: TrainConfig) -> None:
    """Cross-section checks that need no env: which sections the task takes, and how they fit."""
    check_greedy_prior(cfg)
    if cfg.task.name == RADIOLOCATION:
        check_radiolocation_config(cfg)
    else:
        check_gymnasium_config(cfg)


def check_greedy_prior(cfg: TrainConfig) -> None:
    """A greedy prior (``algo.greedy_prior_scale`` of the discrete SAC, ``algo.greedy_prior_speed``
    of the continuous one) reads greedy's score of each action: the radiolocation task with
    ``task.features.greedy_scores`` on and their mean over emitters."""
    features = cfg.task.features
    for name in GREEDY_PRIORS:
        value = getattr(cfg.algo, name, 0.0)
        reads = cfg.task.name == RADIOLOCATION and features.greedy_scores and not features.greedy_scores_per_emitter
        if value > 0 and not reads:
            raise ValueError(
                f"algo.{name}={value} reads greedy's score of each action: it needs the radiolocation task with "
                "task.features.greedy_scores: true and task.features.greedy_scores_per_emitter: false (or algo."
                f"{name}: 0)"
            )


def check_radiolocation_config(cfg: TrainConfig) -> None:
    """The radiolocation task's checks: the action space against the algorithm, the encoder
    against the features, the shield against the world."""
    needed = ALGORITHMS[cfg.algorithm].action_space
    if cfg.env.action_space != needed:
        raise ValueError(f"{cfg.algorithm} needs env.action_space={needed!r}, got {cfg.env.action_space!r}")
    if cfg.model.grid_encoder == "none" and not cfg.task.features.mean_cov:
        raise ValueError(
            "model.grid_encoder='none' (no belief grid input) needs task.features.mean_cov=true, "
            "otherwise the network sees only the seeker pose; allowed: mean_cov=true, or grid_encoder 'cnn' | 'mlp'"
        )
    check_encoder_compatible(cfg)
    check_shield_compatible(cfg)


def check_gymnasium_config(cfg: TrainConfig) -> None:
    """A gymnasium task takes none of the radiolocation task's sections."""
    if cfg.task.features != FeaturesConfig():
        raise ValueError("task.features apply to the radiolocation task only")
    if cfg.task.shield.enabled:
        raise ValueError("task.shield.enabled=true applies to the radiolocation task only, not to gymnasium tasks")
    if cfg.task.constraint.enabled:
        raise ValueError("task.constraint.enabled=true applies to the radiolocation task only, not to gymnasium tasks")


def check_encoder_compatible(cfg: TrainConfig) -> None:
    """The set encoder reads the particle set, and the particle set is read only by it."""
    encoder, m = cfg.model.grid_encoder, cfg.task.features.particle_set
    if encoder == "set" and not m:
        raise ValueError(
            "model.grid_encoder='set' reads a particle set: set task.features.particle_set to M in "
            f"[1, {MAX_PARTICLE_SET}] (e.g. 32), got 0"
        )
    if m and encoder != "set":
        raise ValueError(
            f"task.features.particle_set={m} needs model.grid_encoder='set' (the particle set replaces the grid), "
            f"got {encoder!r}"
        )


def _learn_through() -> list[str]:
    """The learners that learn through the shield (``task.shield.mode='project'``)."""
    return sorted(name for name, cls in ALGORITHMS.items() if cls.learns_through_shield)


def check_shield_compatible(cfg: TrainConfig) -> None:
    """``task.shield`` against the algorithm and the world (radiolocation tasks)."""
    shield = cfg.task.shield
    if not shield.enabled:
        return
    space = ALGORITHMS[cfg.algorithm].action_space
    if shield.mode == "mask" and space != "discrete":
        raise ValueError(
            f"task.shield.mode='mask' needs a discrete-action algorithm (dqn); {cfg.algorithm} is {space}: "
            f"use task.shield.mode='replace' or 'project' ({', '.join(_learn_through())})"
        )
    if shield.mode == "project" and not ALGORITHMS[cfg.algorithm].learns_through_shield:
        raise ValueError(
            f"task.shield.mode='project' needs a continuous learner that learns through the shield "
            f"{_learn_through()}; "
            f"{cfg.algorithm} does not: use task.shield.mode='replace'"
        )
    check_shield(shield.threshold, shield.distance_m, cfg.env.domain_size_m, "task.shield")


def schedule_warnings(cfg: TrainConfig) -> list[str]:
    """One line per schedule that the run's ``collector.total_frames`` cuts short: exploration
    still annealing when training ends, or random actions for every frame. Such a run trains,
    but the policy it ends with is not what its config describes (a DQN at
    ``total_frames=20480`` with the shipped 50,000-frame schedule tracks worse than random)."""
    total = cfg.collector.total_frames
    out = []
    algo = cfg.algo
    annealing = getattr(algo, "eps_annealing_frames", None)
    if annealing is not None and annealing > total and getattr(algo, "eps_init", 0) != getattr(algo, "eps_end", 0):
        eps = algo.eps_init + (algo.eps_end - algo.eps_init) * total / annealing
        out.append(
            f"algo.eps_annealing_frames={annealing} is more than collector.total_frames={total}: epsilon is still "
            f"{eps:.2f} (not {algo.eps_end}) when training ends; lower algo.eps_annealing_frames or train longer"
        )
    noise = getattr(algo, "noise_annealing_frames", None)
    if (
        noise is not None
        and noise > total
        and getattr(algo, "noise_scale_init", 1) != getattr(algo, "noise_scale_end", 1)
    ):
        out.append(
            f"algo.noise_annealing_frames={noise} is more than collector.total_frames={total}: the exploration "
            "noise is still annealing when training ends; lower it or train longer"
        )
    if cfg.collector.init_random_frames >= total:
        out.append(
            f"collector.init_random_frames={cfg.collector.init_random_frames} is at least collector.total_frames="
            f"{total}: every frame is a random action"
        )
    return out


def config_to_dict(cfg: TrainConfig) -> dict[str, Any]:
    return to_dict(cfg)


# Keys an older release saved that this one no longer has, as (algorithm, section, key); a saved
# config (a checkpoint, an exported policy) drops them when read. DQN's ``update_impl``: DQNLoss
# is its only update now (``algo.compile``).
RETIRED_KEYS = frozenset({("dqn", "algo", "update_impl")})


def config_from_saved(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a config saved by ``config_to_dict`` (it names its algorithm); keys of
    ``RETIRED_KEYS`` that an older release saved are dropped (a user's YAML file keeps the
    unknown-key error)."""
    data = dict(data)
    for algorithm, section, key in RETIRED_KEYS:
        if data.get("algorithm") == algorithm and isinstance(data.get(section), dict) and key in data[section]:
            data[section] = {k: v for k, v in data[section].items() if k != key}
    return train_config_from_dict(data["algorithm"], data)


# What a run is: a resume that changed one of these would go on as another run under the old
# one's name (other random streams, episodes, world or network), so it is refused.
RESUME_FIXED = ("algorithm", "seed", "name", "run_dir", "env", "task", "model")


def resumed_config(saved: dict[str, Any], overrides: list[str] | None) -> TrainConfig:
    """The config saved with a checkpoint, with ``key=value`` overrides applied on top;
    ``ValueError`` naming every override that would change what the run is (``RESUME_FIXED``:
    its seed, name, folder, algorithm, world, task or network). Restating a saved value is fine."""
    before = config_to_dict(config_from_saved(saved))
    # both sides under the fields' current names, so an override may name either age of a field
    renamed = renamed_fields(TrainConfig, saved)
    cfg = config_from_saved(merge(renamed, renamed_fields(TrainConfig, parse_overrides(overrides), COMMAND_LINE)))
    after = config_to_dict(cfg)
    changed = [
        f"{key}={_dotted(after, key)!r} (saved {_dotted(before, key)!r})"
        for key in _changed_keys(before, after)
        if key.split(".")[0] in RESUME_FIXED
    ]
    if changed:
        raise ValueError(
            "--resume keeps what the run is; these overrides would change it: "
            + ", ".join(changed)
            + "; start a new run instead (bearingrl train ALGO --config ... name=NEW)"
        )
    return cfg


def _changed_keys(before: Any, after: Any, prefix: str = "") -> list[str]:
    if isinstance(before, dict) and isinstance(after, dict):
        keys = sorted(set(before) | set(after), key=str)
        return [k for key in keys for k in _changed_keys(before.get(key), after.get(key), f"{prefix}{key}.")]
    return [] if before == after else [prefix.rstrip(".")]


def _dotted(tree: dict[str, Any], key: str) -> Any:
    for part in key.split("."):
        tree = tree.get(part) if isinstance(tree, dict) else None
    return tree


def flat_config(cfg: TrainConfig) -> dict[str, Any]:
    """``{"algo.tau": 0.005, ...}`` for loggers that want flat hyper-parameters."""
    out: dict[str, Any] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out[prefix] = node

    walk("", to_dict(cfg))
    return out


__all__ = [
    "CONFIG_DIR",
    "BufferConfig",
    "CheckpointConfig",
    "CollectorConfig",
    "ConstraintConfig",
    "EvalConfig",
    "LoggerConfig",
    "SHIELD_MODES",
    "ShieldConfig",
    "TaskConfig",
    "TrainConfig",
    "UpdateConfig",
    "check_compatible",
    "check_shield_compatible",
    "is_run_name",
    "config_from_saved",
    "config_to_dict",
    "flat_config",
    "load_train_config",
    "resolve_config",
    "RESUME_FIXED",
    "resumed_config",
    "shipped_config_names",
    "train_config_from_dict",
]
