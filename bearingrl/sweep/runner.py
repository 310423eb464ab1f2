"""Run a sweep on Ray Tune: one Tune trial per (setting, seed), each trains then evaluates.

Folder of a sweep (``<out>/<name>/``)::

    sweep.yaml              the resolved sweep (a restarted sweep must match it)
    sweep.json              every trial (name, setting, seed, overrides) and its last known state
    tune/                   Ray Tune's experiment state (what ``Tuner.restore`` reads)
    trials/<trial>/         the training run: config.yaml, checkpoints/, csv/, wandb/ (one offline
                            run, wandb group = the sweep's name), plus evaluation.json (the final
                            policy on the evaluation set, as ``bearingrl compare`` writes it),
                            attempts.jsonl and errors.log

Fault tolerance comes from Tune: ``FailureConfig(max_failures)`` retries a crashing trial, and a
sweep started again with the same name is ``Tuner.restore``d (finished trials are not rerun;
unfinished and errored ones start again). A restarted trial continues from its run's last
checkpoint: the trainer's own checkpoints hold the replay buffer and the RNG state, so they are
not copied into Tune's storage; the trial folder is fixed by the trial's name instead.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from bearingrl.files import FolderBusyError, FolderLock
from bearingrl.processes import join_ray
from bearingrl.sweep import adapter
from bearingrl.sweep.spec import SEED_KEY, Evaluation, SweepError, SweepSpec, Trial, override, split_keys
from bearingrl.yamlio import load_yaml

INSTALL_HINT = 'bearingrl sweep needs Ray Tune: pip install "bearingrl[sweep]" (or: pip install "ray[tune]")'
# Comma-separated trial names that raise at start: checks a set-up's retry and report path.
FAIL_ENV = "BEARINGRL_SWEEP_FAIL"
# A folder: each trial, once its first checkpoint is in Tune's storage, leaves a file there named
# after itself and its node (holding its worker's pid), then waits until a file ``release`` appears (a test of the
# multi-node path stops a node while every trial is known to have a checkpoint). Once per trial.
HOLD_ENV = "BEARINGRL_SWEEP_HOLD"
HOLD_TIMEOUT_S = 300.0
# Keys the sweep sets itself in every trial's config.
SWEEP_OWNED = ("run_dir", "name", "logger.group", "logger.progress_bar")


class MissingRay(RuntimeError):
    """Ray Tune is not installed."""


class TrialFailedOnPurpose(RuntimeError):
    """Raised by a trial named in ``BEARINGRL_SWEEP_FAIL``."""


def import_tune():
    """``(ray, ray.tune)``, or ``MissingRay`` with the install command."""
    try:
        import ray
        from ray import tune
    except ImportError as err:
        raise MissingRay(f"{INSTALL_HINT} ({err})") from None
    return ray, tune


@dataclass
class SweepOutcome:
    """What ``run_sweep`` left: the sweep folder and the trials by state."""

    sweep_dir: Path
    finished: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # trial name -> last error line
    stopped: list[str] = field(default_factory=list)  # stopped early by ASHA, or never ran
    resumed: bool = False


def sweep_dir_of(out: str | Path, name: str) -> Path:
    return Path(out) / name


def trial_overrides(spec: SweepSpec, trial: Trial, trials_dir: Path) -> list[str]:
    """The trial's overrides plus what the sweep owns: its folder, name and wandb group."""
    return [
        *trial.overrides,
        override("run_dir", str(trials_dir)),
        override("name", trial.name),
        override("logger.group", spec.name),
        "logger.progress_bar=false",
    ]


def trial_context(spec: SweepSpec, trials_dir: Path) -> dict[str, Any]:
    """What every trial of the sweep shares (plain values: it travels to the Ray workers)."""
    evaluation = dict(vars(spec.evaluation))
    if evaluation["average"] == 1:  # left out at its default: Tune restores a sweep only with the same keys
        del evaluation["average"]
    context = {
        "algorithm": spec.algorithm,
        "config": spec.config,
        "trials_dir": str(trials_dir),
        "evaluation": evaluation,
    }
    if spec.asha is not None:  # left out without one: Tune restores a sweep only with the same keys
        context["required_metric"] = spec.asha.metric
    return context


def validate(spec: SweepSpec, trials_dir: Path) -> dict[str, Any]:
    """Check every swept key, then every trial's full training config, and the evaluation set,
    before anything runs. Returns ``{trial name: resolved config dict}``; ``SweepError`` names
    the key (and the trial) that fails."""
    where = f"sweep file {spec.source}"
    for key in [*spec.config_keys, *([SEED_KEY] if spec.seeds is not None else [])]:
        if key in SWEEP_OWNED:
            raise SweepError(f"{where}: space key {key!r} is set by the sweep itself; it cannot be swept")
    for item in spec.overrides:
        if item.split("=", 1)[0].strip() in SWEEP_OWNED:
            raise SweepError(f"{where}: override {item!r} is set by the sweep itself")
    try:
        base = adapter.trial_config(spec.algorithm, spec.config, spec.overrides)
    except (ValueError, FileNotFoundError) as err:
        raise SweepError(f"{where}: base config: {err}") from None
    for entry, values in spec.space.items():  # one key at a time: the error names it
        probe = values[0] if isinstance(values, list) else _probe_value(values)
        names = split_keys(entry)
        probes = zip(names, probe) if len(names) > 1 else [(entry, probe)]
        for key, value in probes:
            try:
                adapter.trial_config(spec.algorithm, spec.config, [*spec.overrides, override(key, value)])
            except ValueError as err:
                raise SweepError(f"{where}: space key {key!r}: {err}") from None
    resolved = {}
    for trial in spec.trials():
        try:
            cfg = adapter.trial_config(spec.algorithm, spec.config, trial_overrides(spec, trial, trials_dir))
        except ValueError as err:
            values = ", ".join(trial.overrides[len(spec.overrides) :])
            raise SweepError(f"{where}: trial {trial.name} ({values}): {err}") from None
        resolved[trial.name] = adapter.config_dict(cfg)
        if (reason := adapter.cannot_average(cfg, spec.evaluation.average)) is not None:
            raise SweepError(f"{where}: evaluation.average: trial {trial.name}: {reason}")
    e = spec.evaluation
    try:
        adapter.make_eval_set(e.set, e.env, e.episodes, e.seed, e.chunk_size, e.burn_in_steps)
    except (ValueError, TypeError) as err:
        raise SweepError(f"{where}: evaluation: {err}") from None
    if spec.asha is not None and base.eval.interval_frames == 0:
        raise SweepError(f"{where}: asha needs in-training evaluations; eval.interval_frames is 0")
    return resolved


def _probe_value(dist: dict[str, Any]) -> Any:
    ((kind, args),) = dist.items()
    return args[0]


# --------------------------------------------------------------------------- one trial


def _append(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        f.write(text)


def last_in_training_evaluation(trial_dir: Path) -> dict[str, float]:
    """The last logged value of every in-training evaluation metric of a trial
    (``csv/scalars/eval/<name>.csv`` -> ``eval/<name>``)."""
    out = {}
    for path in sorted((Path(trial_dir) / "csv" / "scalars" / "eval").glob("*.csv")):
        curve = adapter.read_curve(trial_dir, f"eval/{path.stem}")
        if curve is not None and len(curve[1]):
            out[f"eval/{path.stem}"] = float(curve[1][-1])
    return out


def final_metrics(evaluation_file: Path, frames: int | None = None) -> dict[str, Any]:
    """What a finished trial reports to Tune: ``final/<metric>`` of its evaluation file, with
    the last in-training evaluation's ``eval/<metric>`` values (a scheduler such as ASHA
    requires its metric in every report, the last one included)."""
    data = json.loads(evaluation_file.read_text())
    out: dict[str, Any] = last_in_training_evaluation(evaluation_file.parent)
    out.update({f"final/{k}": v["value"] for k, v in data["summary"].items()})
    out["done"] = True
    if frames is not None:
        out["frames"] = frames
    return out


def run_trial(
    context: dict[str, Any],
    trial: dict[str, Any],
    report: Callable[[dict[str, Any]], None],
    *,
    work_dir: str | Path | None = None,
    save: Callable[[dict[str, Any], Path], None] | None = None,
    attempt: dict[str, Any] | None = None,
) -> None:
    """Train and evaluate one trial (``trial``: name and overrides; ``context``: the sweep's
    algorithm, base config, evaluation set and folder), calling ``report`` with each in-training
    evaluation and, last, the final evaluation. A trial whose evaluation file exists is not run
    again; one with a checkpoint continues from it.

    ``work_dir`` is the trial's run folder (default: ``<trials_dir>/<name>``, the sweep's own).
    With ``save``, the folder is also handed to ``save(metrics, work_dir)`` after each trainer
    checkpoint and after a failed attempt, and the final report goes through ``save`` instead
    of ``report``: what a Tune trial uses to copy its run folder into the tuner's storage (a
    retried attempt, on whatever node, starts from the last folder saved). ``attempt``: more
    to record in the attempt's line of ``attempts.jsonl`` (the Tune trial names its node).
    """
    work_dir = Path(work_dir) if work_dir is not None else Path(context["trials_dir"]) / trial["name"]
    evaluation_file = work_dir / "evaluation.json"
    finish = report if save is None else (lambda metrics: save(metrics, work_dir))
    if evaluation_file.is_file():
        finish(final_metrics(evaluation_file))
        return
    required = context.get("required_metric")  # a scheduler's metric: every report needs it
    last_eval: dict[str, Any] = {}
    total_frames = 0

    def saved_metrics(frames: int | None) -> dict[str, Any] | None:
        """What goes with a saved folder: the last evaluation's metrics where they are of
        ``frames`` (None: whatever came last), else the frames alone; None where a scheduler's
        metric would be missing."""
        if frames is None or last_eval.get("frames") == frames:
            metrics = dict(last_eval) or {"frames": 0}
        else:
            metrics = {"frames": frames}
        return None if required is not None and required not in metrics else metrics

    def on_checkpoint(path: Path) -> None:
        frames = adapter.checkpoint_frames(path)
        if save is not None and frames < total_frames and (metrics := saved_metrics(frames)) is not None:
            save(metrics, work_dir)  # the final checkpoint travels with the final report

    try:
        if trial["name"] in os.environ.get(FAIL_ENV, "").split(","):
            raise TrialFailedOnPurpose(f"trial {trial['name']} fails on purpose ({FAIL_ENV} names it)")
        overrides = [*trial["overrides"], override("run_dir", str(work_dir.parent)), override("name", work_dir.name)]
        cfg = adapter.trial_config(context["algorithm"], context["config"], overrides)
        total_frames = cfg.collector.total_frames
        e = context["evaluation"]
        eval_set = adapter.make_eval_set(
            e["set"], e["env"], e["episodes"], e["seed"], e["chunk_size"], e["burn_in_steps"]
        )

        def on_eval(metrics: dict[str, float]) -> bool:
            last_eval.clear()
            last_eval.update({k: v for k, v in metrics.items() if isinstance(v, (int, float))})
            # the in-training evaluation at the end of the budget is not reported: ASHA stops a
            # trial that reports at its max_t, which would cut it off before the final
            # evaluation below (what makes it a finished trial)
            if metrics.get("frames", 0) < cfg.collector.total_frames:
                report(dict(last_eval))
            return False

        outcome = adapter.train_and_evaluate(
            cfg, eval_set, on_eval, average=e.get("average", 1), on_checkpoint=on_checkpoint
        )
    except Exception as err:
        _append(work_dir / "errors.log", f"--- {time.strftime('%Y-%m-%d %H:%M:%S')}\n{traceback.format_exc()}")
        _append(
            work_dir / "attempts.jsonl", json.dumps({"time": time.time(), **(attempt or {}), "error": repr(err)}) + "\n"
        )
        if save is not None and (metrics := saved_metrics(None)) is not None:
            save(metrics, work_dir)  # the record of this attempt reaches the driver too
        raise
    _append(
        work_dir / "attempts.jsonl",
        json.dumps(
            {
                "time": time.time(),
                **(attempt or {}),
                "started_from_frames": outcome.started_from_frames,
                "frames": outcome.summary["frames"],
                "wall_s": outcome.summary["wall_s"],
            }
        )
        + "\n",
    )
    # the policy is named from the trial's folder (``.`` or ``policy_avg<K>.pt``): the folder
    # moves (from a node's scratch space to the driver's sweep folder) and stays self-contained
    evaluation = replace(outcome.evaluation, label=os.path.relpath(outcome.evaluation.label, work_dir))
    adapter.write_evaluation(evaluation, evaluation_file)
    finish(final_metrics(evaluation_file, outcome.summary["frames"]))


def _hold(name: str, node: str) -> None:
    """``HOLD_ENV``: the first time this trial saves, say so and wait for ``release``."""
    folder = os.environ.get(HOLD_ENV)
    if not folder or any(Path(folder).glob(f"{name}@*")):
        return
    (Path(folder) / f"{name}@{node}").write_text(f"{os.getpid()}\n")  # the trial's worker process
    deadline = time.monotonic() + HOLD_TIMEOUT_S
    while not (Path(folder) / "release").exists() and time.monotonic() < deadline:
        time.sleep(0.2)


def tune_trainable(config: dict[str, Any]) -> None:
    """The Tune function trainable: ``run_trial`` in a scratch folder of the node it runs on,
    reporting through ``ray.tune.report``. The run folder reaches the driver only through
    Tune's storage: a copy goes with each trainer checkpoint, a failed attempt and the final
    report (a Tune checkpoint), and a retried attempt starts from the last copy
    (``tune.get_checkpoint``), wherever it runs; nothing is read from or written to the
    driver's disk."""
    import tempfile

    import ray
    from ray import tune

    name = config["trial"]["name"]
    node = ray.get_runtime_context().get_node_id()
    scratch = Path(tempfile.mkdtemp(prefix=f"bearingrl-{name}-"))
    work_dir = scratch / name
    try:
        checkpoint = tune.get_checkpoint()
        if checkpoint is not None:
            checkpoint.to_directory(str(work_dir))

        def save(metrics: dict[str, Any], folder: Path) -> None:
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(folder)))
            _hold(name, node)

        run_trial(
            config["sweep"],
            config["trial"],
            lambda metrics: tune.report(metrics),
            work_dir=work_dir,
            save=save,
            attempt={"node": node},
        )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# --------------------------------------------------------------------------- the sweep


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _check_same_sweep(sweep_dir: Path, spec: SweepSpec) -> bool:
    """True when ``sweep_dir`` holds this sweep already (a restart); ``SweepError`` if another."""
    saved = sweep_dir / "sweep.yaml"
    if not saved.is_file():
        return False
    before = load_yaml(saved.read_text())
    # evaluation keys added since a sweep was started take their defaults (it still resumes)
    before["evaluation"] = {**vars(Evaluation()), **(before.get("evaluation") or {})}
    if "seeds" not in before:  # saved when the seeds were a space key: the same sweep
        space = dict(before.get("space") or {})
        before = {**before, "seeds": space.pop(SEED_KEY, None), "space": space}
    now = spec.to_dict()
    if before != now:
        changed = sorted(k for k in now if before.get(k) != now[k])
        raise SweepError(
            f"sweep {spec.name!r} in {sweep_dir} was started with a different sweep file (changed: {changed}); "
            "give the new sweep another name, or remove the folder"
        )
    return True


def _trial_records(spec: SweepSpec, trials: list[Trial], trials_dir: Path) -> list[dict[str, Any]]:
    return [
        {
            "name": t.name,
            "setting": t.setting.id,
            "label": t.setting.label(spec.algorithm),
            "values": t.setting.values,
            "seed": t.seed,
            "overrides": trial_overrides(spec, t, trials_dir),
        }
        for t in trials
    ]


def _ray_init(ray, address: str | None) -> None:
    """Start local Ray, or join the cluster at ``address``; a cluster that cannot be joined is
    a ``SweepError`` naming ``--address`` (raised before the sweep writes anything)."""
    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if not address:
        # "local": a Ray of its own, never a cluster that ``ray start`` left running on this machine
        ray.init(address="local", num_cpus=os.cpu_count() or 1, include_dashboard=False)
        return
    try:
        join_ray(ray, address)
    except ValueError as err:
        raise SweepError(str(err)) from err.__cause__


def run_sweep(
    spec: SweepSpec,
    out: str | Path = "runs/sweeps",
    *,
    address: str | None = None,
    storage: str | None = None,
    cpus_per_trial: float | None = None,
    verbose: int = 1,
    log: Callable[[str], None] = print,
) -> SweepOutcome:
    """Validate every trial, then run (or resume) the sweep on Ray Tune.

    ``address``: None starts a local Ray with the machine's cores (unless Ray is already
    initialised in this process); ``"auto"`` or ``"ray://host:port"`` joins a cluster.
    ``storage``: where Tune keeps the experiment and every trial's run folder (its
    ``storage_path``): a folder every node can reach (a shared file system) or a URI such as
    ``s3://bucket/sweeps``; None keeps it in the sweep folder, enough for one machine. The
    trials' folders are copied from there into ``<out>/<name>/trials`` when the sweep ends.
    ``cpus_per_trial`` overrides the sweep file's.
    """
    ray, tune = import_tune()
    sweep_dir = sweep_dir_of(out, spec.name).resolve()
    trials_dir = sweep_dir / "trials"
    resolved = validate(spec, trials_dir)
    trials = spec.trials()
    resumed = _check_same_sweep(sweep_dir, spec)
    cpus = float(cpus_per_trial if cpus_per_trial is not None else spec.cpus_per_trial)
    _check_storage(storage)
    _ray_init(ray, address)  # before anything is written: a cluster that cannot be joined writes nothing
    _check_cpus(ray, cpus)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    lock = FolderLock(sweep_dir, "sweep")
    try:
        lock.acquire()  # one sweep writes a sweep folder at a time
    except FolderBusyError as err:
        raise SweepError(str(err)) from None
    try:
        return _run_locked(spec, tune, sweep_dir, trials_dir, resolved, trials, resumed, cpus, storage, verbose, log)
    finally:
        lock.release()


def _check_cpus(ray, cpus: float) -> None:
    """``SweepError`` when one trial asks for more CPUs than the whole cluster has: Tune would
    wait for ever for a slot that cannot come."""
    total = float(ray.cluster_resources().get("CPU", 0.0))
    if cpus > total:
        raise SweepError(
            f"--cpus-per-trial (or the sweep file's cpus_per_trial) asks for {cpus:g} CPUs a trial, but the Ray "
            f"cluster has {total:g} in all, so no trial could start; ask for at most {total:g}"
        )


STORAGE_TIMEOUT_S = 20.0  # how long a --storage URI may take to answer before the sweep gives up


def _check_uri(storage: str, timeout_s: float = STORAGE_TIMEOUT_S) -> None:
    """A ``--storage`` URI (``s3://...``, ``gs://...``) must name a file system pyarrow knows and
    answer a look at its path within ``timeout_s`` (Tune would otherwise fail with a traceback
    after the sweep started, or wait)."""
    import threading

    outcome: dict[str, Any] = {}

    def look() -> None:
        try:
            from pyarrow import fs

            filesystem, path = fs.FileSystem.from_uri(storage)
            filesystem.get_file_info(path)
        except Exception as err:  # pyarrow's ArrowInvalid, OSError from the network, ...
            outcome["error"] = (str(err).strip().splitlines() or [type(err).__name__])[0]

    thread = threading.Thread(target=look, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise SweepError(f"--storage {storage}: no answer within {timeout_s:g} s; check the URI and the network")
    if "error" in outcome:
        raise SweepError(f"--storage {storage}: cannot be reached ({outcome['error'][:300]})")


def _check_storage(storage: str | None) -> None:
    """A local ``--storage`` folder must be creatable and writable; a URI must answer
    (``_check_uri``). Both before anything is written."""
    if storage is None:
        return
    if "://" in storage:
        _check_uri(storage)
        return
    path = Path(storage).expanduser()
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise SweepError(f"--storage {storage}: {probe} is a file, so no folder can be made there")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise SweepError(f"--storage {storage}: {probe} is not writable")


def _run_locked(spec, tune, sweep_dir, trials_dir, resolved, trials, resumed, cpus, storage, verbose, log):
    records = _trial_records(spec, trials, trials_dir)
    _write(sweep_dir / "sweep.yaml", yaml.safe_dump(spec.to_dict(), sort_keys=False))
    sweep_json = sweep_dir / "sweep.json"
    states = json.loads(sweep_json.read_text()).get("states", {}) if sweep_json.is_file() else {}
    _write(sweep_json, json.dumps({"sweep": spec.to_dict(), "trials": records, "states": states}, indent=2))

    context = trial_context(spec, trials_dir)
    param_space = {
        "sweep": context,
        "trial": tune.grid_search([{"name": r["name"], "overrides": r["overrides"]} for r in records]),
    }
    trainable = tune.with_resources(tune_trainable, {"cpu": cpus})
    storage_path, experiment = (str(sweep_dir), "tune") if storage is None else (storage, spec.name)
    tune_dir = f"{storage_path.rstrip('/')}/{experiment}"
    if resumed and tune.Tuner.can_restore(tune_dir):
        log(f"resuming sweep {spec.name} from {tune_dir}")
        tuner = tune.Tuner.restore(
            tune_dir, trainable=trainable, resume_unfinished=True, resume_errored=True, param_space=param_space
        )
    else:
        log(f"sweep {spec.name}: {len(trials)} trials into {sweep_dir}")
        tuner = tune.Tuner(
            trainable,
            param_space=param_space,
            tune_config=tune.TuneConfig(
                num_samples=1,
                scheduler=_scheduler(spec, max(c["collector"]["total_frames"] for c in resolved.values())),
                trial_name_creator=_trial_name,
                trial_dirname_creator=_trial_name,
                reuse_actors=True,  # a trial after another on the same slot skips the imports (seconds each)
            ),
            run_config=tune.RunConfig(
                name=experiment,
                storage_path=storage_path,
                failure_config=tune.FailureConfig(max_failures=spec.max_failures),
                checkpoint_config=tune.CheckpointConfig(num_to_keep=1),  # each holds the whole run folder
                verbose=verbose,
            ),
        )
    results = tuner.fit()
    outcome = SweepOutcome(sweep_dir, resumed=resumed)
    fetched: dict[str, str] = {}
    for result in results:
        name = result.config["trial"]["name"]
        if (source := fetch_trial_folder(result.checkpoint, trials_dir / name, states.get(name, {}))) is not None:
            fetched[name] = source
        if result.error is not None:
            outcome.failed[name] = _last_line(result.error)
        elif (trials_dir / name / "evaluation.json").is_file():
            outcome.finished.append(name)
        else:
            outcome.stopped.append(name)
    states = {n: {"state": "finished"} for n in outcome.finished}
    states.update({n: {"state": "failed", "error": e} for n, e in outcome.failed.items()})
    states.update({n: {"state": "stopped"} for n in outcome.stopped})
    for name, source in fetched.items():
        states[name]["from"] = source
    _write(sweep_json, json.dumps({"sweep": spec.to_dict(), "trials": records, "states": states}, indent=2))
    return outcome


def fetch_trial_folder(checkpoint, folder: Path, state: dict[str, Any]) -> str | None:
    """Copy a trial's run folder from its last Tune checkpoint into ``folder`` (the sweep's
    ``trials/<name>``), replacing what was there only once the copy is whole. Returns the
    checkpoint's path, or None: no checkpoint, or this one was fetched before (``state["from"]``
    names it and the folder is there)."""
    if checkpoint is None:
        return None
    source = str(checkpoint.path)
    if state.get("from") == source and folder.is_dir():
        return source
    incoming, old = folder.with_name(f".{folder.name}.incoming"), folder.with_name(f".{folder.name}.old")
    for leftover in (incoming, old):
        shutil.rmtree(leftover, ignore_errors=True)
    checkpoint.to_directory(str(incoming))
    if folder.exists():
        folder.rename(old)
    incoming.rename(folder)
    shutil.rmtree(old, ignore_errors=True)
    return source


def _trial_name(trial) -> str:
    return trial.config["trial"]["name"]


def _last_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    cause = [line for line in text if "Error" in line or "Exception" in line]
    return (cause[-1] if cause else text[-1] if text else repr(error)).strip()


def _scheduler(spec: SweepSpec, max_frames: int):
    if spec.asha is None:
        return None
    from ray.tune.schedulers import ASHAScheduler

    a = spec.asha
    return ASHAScheduler(
        time_attr="frames",
        metric=a.metric,
        mode=a.mode,
        max_t=max_frames,
        grace_period=a.grace_period_frames,
        reduction_factor=a.reduction_factor,
    )


__all__ = [
    "FAIL_ENV",
    "HOLD_ENV",
    "INSTALL_HINT",
    "MissingRay",
    "SweepOutcome",
    "import_tune",
    "last_in_training_evaluation",
    "run_sweep",
    "run_trial",
    "validate",
]
