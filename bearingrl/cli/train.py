"""``bearingrl train {dqn,ddpg,td3,sac,csac} --config NAME|PATH key=value ... [--resume PATH] [--wandb MODE]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# the names of bearingrl.algorithms.registry.ALGORITHMS (tested equal), kept here so that --help imports no torch
ALGORITHMS = ("dqn", "ddpg", "td3", "sac", "csac")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``train`` options."""
    parser.add_argument("algorithm", choices=ALGORITHMS, help="which learner to train")
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="key=value",
        help="dotted overrides, e.g. collector.total_frames=20000 env.n_particles=500 algo.tau=0.01",
    )
    # nargs="+" so that overrides may also follow the path: --config PATH key=value ...
    parser.add_argument(
        "--config",
        nargs="+",
        metavar=("CONFIG", "key=value"),
        help="a shipped config name (dqn, ddpg, td3, sac) or a YAML path, then optional overrides "
        "(default: the shipped config of the algorithm's name)",
    )
    parser.add_argument(
        "--resume",
        nargs="+",
        metavar=("PATH", "key=value"),
        help="continue a run from a checkpoint file or a run directory (its saved config is used; "
        "overrides apply on top, e.g. collector.total_frames=400000)",
    )
    parser.add_argument(
        "--wandb", choices=("offline", "online", "disabled"), help="wandb mode (default: logger.wandb_mode, offline)"
    )
    parser.add_argument("--check", action="store_true", help="validate the config, print it and exit")


def _split(args: argparse.Namespace) -> tuple[str | None, str | None, list[str]]:
    """(config path, resume path, all overrides) from the three places overrides may appear."""
    overrides = list(args.overrides or [])
    config = resume = None
    if args.config:
        config, overrides = args.config[0], overrides + args.config[1:]
    if args.resume:
        resume, overrides = args.resume[0], overrides + args.resume[1:]
    return config, resume, overrides


def _fail(err: BaseException) -> int:
    message = str(err) if isinstance(err, (ValueError, FileNotFoundError)) else f"{type(err).__name__}: {err}"
    print(f"bearingrl train: {message.splitlines()[0] if message else type(err).__name__}", file=sys.stderr)
    return 2


# The learner and config the README recommends (one seed of the shipped SAC's recipe, every seed
# of which beats greedy on the test sets); an algorithm's plain config is a starting point only.
RECOMMENDED = ("sac", "sac_entropy_shield")


def plain_config_note(algorithm: str) -> str:
    """What ``train ALGO`` without ``--config`` prints first: that it trains the plain config,
    and the command for the recommended learner instead."""
    learner, config = RECOMMENDED
    return (
        f"note: no --config, so this trains the plain {algorithm}.yaml, a starting point no shipped result "
        f"rests on (the plain dqn, ddpg and td3 runs are behind greedy); the recommended learner is "
        f"bearingrl train {learner} --config {config} (one seed, "
        f"about 10 min on 2 cores) or bearingrl recipe {config} (five seeds, chosen on validation)"
    )


def _next_step(trainer, algorithm: str) -> str:
    """What to do with an interrupted run, by what it left: resume it, or start it again."""
    from bearingrl.training.checkpoint import list_checkpoints

    if list_checkpoints(trainer.run_dir):
        return f"continue from the last checkpoint with bearingrl train {algorithm} --resume {trainer.run_dir}"
    return (
        f"no checkpoint was saved, so there is nothing to resume: start it again with the same command "
        f"(run {trainer.name} in {trainer.run_dir.parent} starts afresh)"
    )


def _override_keys(overrides: list[str]) -> list[tuple[str, ...]]:
    return [tuple(item.split("=", 1)[0].strip().split(".")) for item in overrides if "=" in item]


def _allocation_failure(err: BaseException) -> str | None:
    """The first line of an out-of-memory error (Python's, torch's CPU or CUDA allocator's), or None."""
    text = str(err).strip()
    line = text.splitlines()[0] if text else type(err).__name__
    if isinstance(err, MemoryError):
        return line
    markers = ("can't allocate memory", "CUDA out of memory", "out of memory", "DefaultCPUAllocator")
    if isinstance(err, RuntimeError) and any(m in text for m in markers):
        return next((ln for ln in text.splitlines() if any(m in ln for m in markers)), line).strip()
    return None


def _check_device(device: str) -> None:
    """``ValueError`` for a device this machine does not have (``cuda:7`` on one GPU)."""
    import torch

    dev = torch.device(device)
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0 or (dev.index or 0) >= count:
            allowed = f"a device of this machine ({count} CUDA devices)"
            raise ValueError(f"TrainConfig.device must be {allowed}, got {device!r}")
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"TrainConfig.device must be a device of this machine (no MPS), got {device!r}")


def run(args: argparse.Namespace) -> int:
    """Validate the config and build the whole run (env, transforms, networks, loss, buffer,
    collector) without writing anything; ``--check`` then prints the config, otherwise the run
    trains (or resumes) and prints its summary as JSON. Every error before training is one
    line on stderr and exit status 2, with no run directory created or changed."""
    from bearingrl.compose import COMMAND_LINE
    from bearingrl.training.config import RADIOLOCATION, config_to_dict, load_train_config_sources

    config, resume, overrides = _split(args)
    try:
        if resume:
            from bearingrl.training.checkpoint import load_checkpoint
            from bearingrl.training.trainer import resumed_config

            saved = load_checkpoint(resume)
            if saved["algorithm"] != args.algorithm:
                raise ValueError(f"{resume} is a {saved['algorithm']} run, not {args.algorithm}")
            if args.config:
                print(f"note: --resume uses the checkpoint's config; ignoring --config {config}", file=sys.stderr)
            cfg = resumed_config(saved["config"], overrides)
            known = {".".join(k): COMMAND_LINE for k in _override_keys(overrides)}
            known_default = f"checkpoint {saved['path']}"
        else:
            cfg, known = load_train_config_sources(args.algorithm, config, overrides)
            known_default = None
        _check_device(cfg.device)
    except (ValueError, FileNotFoundError, OSError) as err:
        return _fail(ValueError(f"cannot resume {resume}: {err}") if resume and isinstance(err, ValueError) else err)
    import torch

    from bearingrl.training.trainer import OffPolicyTrainer, RunExistsError

    torch.set_num_threads(cfg.threads)
    try:  # builds everything; writes nothing (the run directory is made when training starts)
        if resume:
            trainer = OffPolicyTrainer(resume=resume, overrides=overrides, wandb_mode=args.wandb)
        else:
            trainer = OffPolicyTrainer(cfg, wandb_mode=args.wandb)
    except RunExistsError as err:  # a new run never writes into another run's directory
        return _fail(err)
    except Exception as err:  # a config the dataclasses accept but the run cannot be built from
        where = f"cannot resume {resume}" if resume else "the run cannot be built"
        detail = str(err) if isinstance(err, ValueError) else f"{type(err).__name__}: {err}"
        return _fail(ValueError(f"{where}: {detail}"))
    from bearingrl.training.config import schedule_warnings

    if config is None and not resume and cfg.task.name == RADIOLOCATION:  # the run can be built: what it is
        print(plain_config_note(args.algorithm), file=sys.stderr)
    for line in schedule_warnings(trainer.cfg):  # and what it will not do
        print(f"warning: {line}", file=sys.stderr)
    if args.check:  # the resolved config, each value with where it came from
        from bearingrl.compose import annotated_yaml

        trainer.close()
        print(annotated_yaml(config_to_dict(cfg), known, default=known_default))
        return 0
    try:
        trainer.start()
    except (ValueError, OSError) as err:  # the name is taken (RunExistsError), or run_dir unwritable
        trainer.close()
        return _fail(err)
    print(f"run directory: {trainer.run_dir}", file=sys.stderr)
    import signal

    previous = signal.signal(signal.SIGTERM, lambda signum, frame: trainer.request_stop())
    try:
        summary = trainer.run()
    except KeyboardInterrupt:  # a half-done iteration is not saved: resume from the last checkpoint
        print(f"\ninterrupted; {_next_step(trainer, args.algorithm)}", file=sys.stderr)
        return 130
    except OSError as err:  # a full disk, a folder made read-only under the run: one line, resumable
        print(
            f"bearingrl train: {err.strerror or err}; once that is fixed, {_next_step(trainer, args.algorithm)}",
            file=sys.stderr,
        )
        return 1
    except (MemoryError, RuntimeError) as err:  # the allocator said no: one line, resumable or restartable
        if (line := _allocation_failure(err)) is None:
            raise
        print(
            f"bearingrl train: out of memory ({line}); lower buffer.size, task.num_envs or env.n_particles, "
            f"or free memory, then {_next_step(trainer, args.algorithm)}",
            file=sys.stderr,
        )
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
        trainer.close()
    if summary.get("preempted"):
        print(
            f"stopped by SIGTERM at {summary['frames']} frames, checkpoint saved; continue with "
            f"bearingrl train {args.algorithm} --resume {trainer.run_dir}",
            file=sys.stderr,
        )
        return 143
    last = {k: round(v, 3) for k, v in summary["last_eval"].items() if isinstance(v, float)}
    print(
        json.dumps(
            {"run_dir": summary["run_dir"], "frames": summary["frames"], "wall_s": round(summary["wall_s"], 1), **last}
        )
    )
    from bearingrl.training.checkpoint import list_checkpoints

    saved = len(list_checkpoints(Path(summary["run_dir"])))
    from bearingrl.evaluation.suite import validation_set_of

    radio = cfg.task.name == RADIOLOCATION
    eval_set = validation_set_of(cfg.env) if radio else None
    print(next_steps(summary["run_dir"], args.algorithm, radio, saved, eval_set), file=sys.stderr)
    return 0


def next_steps(
    run_dir: str,
    algorithm: str,
    radiolocation: bool = True,
    checkpoints: int = 5,
    eval_set: str | None = "v2val_default",
) -> str:
    """The lines ``train`` ends with (on stderr, after the JSON summary on stdout): where the
    run is and the commands that use it. Evaluation, comparison and export need a
    radiolocation run; resuming works for every run. ``eval_set``: the validation set of the
    run's world (``evaluation.suite.validation_set_of``), ``None`` when no set has it."""
    lines = [f"run saved in {run_dir} (config.yaml, checkpoints/, csv/). Next:"]
    k = max(1, min(5, checkpoints))  # the average the run's checkpoints allow
    policy = f"policy_avg{k}.pt"
    if radiolocation:
        lines += [
            f"  bearingrl export {run_dir} {run_dir}/{policy} --average {k}  # the last {k} checkpoints' mean",
            f"  bearingrl compare --eval-set {eval_set} --policies greedy,{run_dir}/{policy} --out {run_dir}/compare"
            "  # on validation episodes of its world"
            if eval_set is not None
            else f"  bearingrl compare --eval-set SET --policies greedy,{run_dir}/{policy} --out {run_dir}/compare"
            "  # no validation set has its world: name one",
            f"  bearingrl evaluate --policy {run_dir} --out {run_dir}/eval  # the latest checkpoint alone",
        ]
    lines.append(f"  bearingrl train {algorithm} --resume {run_dir} collector.total_frames=N  # on to N frames")
    return "\n".join(lines)
