"""Chunks of a resumable evaluation run in several worker processes (``compare --workers N``).

With a set whose chunks are independent (``chunk_policy_seeds``: suite v2), a chunk's records
depend only on the policy, the world, the chunk's seed and its size (``evaluation.chunks``).
``fill_chunk_caches`` runs every chunk that is not yet in a comparison's chunk folder on
``workers`` processes, one task per chunk, and stores each one as it finishes (atomically, as a
serial run does). The comparison that follows loads them all and writes its tables from them,
so the tables equal a serial run's on the same CPU; a kill keeps the finished chunks and a rerun
runs only the others.

With a Ray cluster's ``address`` (``compare --address``) the chunks run as Ray tasks on its
nodes instead (``threads`` CPUs each); each task returns its records, and the calling process
stores them, so the nodes need no file system in common with it.

Only policies named by a spec (a planner, a shipped policy, a checkpoint path) can go to a
worker, which prepares the same spec in the same world; a module handed over in Python has no
fingerprint and runs in the calling process as before.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bearingrl.config import EnvConfig, to_dict


@dataclass(frozen=True)
class ChunkTask:
    """One chunk to run: the policy's spec text in the world ``env``, the chunk's ``index``,
    ``env_seed`` and ``size``, whether it records its first episode's frames, and the chunk
    folder it goes to."""

    spec: str
    env: EnvConfig
    index: int
    env_seed: int
    size: int
    frames: bool
    folder: str


def missing_chunks(specs: Sequence, eval_set, folder: str | Path, record_episode: bool = True) -> list[ChunkTask]:
    """The chunks of ``eval_set`` that ``specs`` (spec strings, ``PolicySpec`` or
    ``PreparedPolicy``) have not yet stored in the chunk folder ``folder``; empty unless the set's
    chunks are independent. A spec that cannot be prepared is left out (the comparison reports
    it)."""
    from bearingrl.evaluation.chunks import ChunkCache
    from bearingrl.evaluation.eval_set import chunk_seeds
    from bearingrl.evaluation.policy_spec import PolicyError, prepare_policy

    if not eval_set.chunk_policy_seeds:
        return []
    tasks = []
    for spec in specs:
        try:
            prepared = prepare_policy(spec, eval_set.env)  # a PreparedPolicy comes back as is
        except (PolicyError, ValueError):
            continue
        if not prepared.fingerprint:  # a module handed over in Python: no spec to send
            continue
        text = prepared.label  # a spec's label is its stripped text, which a worker prepares again
        cache = ChunkCache(folder, prepared.slug, prepared.label, prepared.fingerprint, prepared.env_config)
        for index, (env_seed, size) in enumerate(chunk_seeds(eval_set.seed, eval_set.episodes, eval_set.chunk_size)):
            if not cache.path(index, env_seed, size).is_file():
                frames = record_episode and index == 0
                tasks.append(ChunkTask(text, eval_set.env, index, env_seed, size, frames, str(folder)))
    return tasks


# Per worker process: prepared policies by (spec, world), so that a worker prepares each once.
_PREPARED: dict[tuple[str, str], Any] = {}


def _worker_setup(threads: int) -> None:
    """A chunk worker's torch threads, and no warning for a policy run outside its training world
    (the comparison that stores the chunks says so once)."""
    import warnings

    import torch

    torch.set_num_threads(max(1, int(threads)))
    warnings.filterwarnings("ignore", message=".*runs outside the world it was trained on.*")


def _start_worker(threads: int) -> None:
    from bearingrl.processes import die_with_parent

    die_with_parent()  # a killed compare leaves no worker behind
    _worker_setup(threads)


def _prepared(task: ChunkTask):
    """The task's ``PreparedPolicy``, prepared once per process."""
    from bearingrl.evaluation.policy_spec import prepare_policy

    key = (task.spec, json.dumps(to_dict(task.env), sort_keys=True, default=str))
    if key not in _PREPARED:
        _PREPARED[key] = prepare_policy(task.spec, task.env)
    return _PREPARED[key]


def _cache(task: ChunkTask):
    from bearingrl.evaluation.chunks import ChunkCache

    prepared = _prepared(task)
    return ChunkCache(task.folder, prepared.slug, prepared.label, prepared.fingerprint, prepared.env_config)


def run_chunk_task(task: ChunkTask) -> int:
    """Run one chunk and store it in its folder (a chunk already there is kept); the env steps
    it ran. ``PolicyError`` when the policy misbehaves, as in a serial run."""
    cache = _cache(task)
    if cache.load(task.index, task.env_seed, task.size, task.frames) is None:
        cache.save(task.index, task.env_seed, task.size, *chunk_records(task))
    return task.size * _prepared(task).env_config.horizon


def chunk_records(task: ChunkTask, threads: int | None = None):
    """Run one chunk and return ``(records, frames)`` without storing them (a Ray task's body;
    ``threads`` sets the torch threads of the process it runs in)."""
    from bearingrl.evaluation.evaluator import run_chunk

    if threads is not None:
        _worker_setup(threads)
    return run_chunk(_prepared(task), task.env_seed, task.size, task.frames)


@contextlib.contextmanager
def ray_cluster(address: str):
    """The ``ray`` module connected to the cluster at ``address`` (or to the one this process is
    already connected to), disconnected afterwards if it was connected here; ``ValueError`` when
    Ray is not installed."""
    from bearingrl.processes import join_ray

    try:
        import ray
    except ImportError as err:
        raise ValueError(f"--address needs Ray (pip install 'ray[tune]'): {err}") from None
    started = join_ray(ray, address, log_to_driver=False)
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _ray_chunks(ray, tasks: Sequence[ChunkTask], threads: int, log, bar) -> list[str]:
    """One Ray task per chunk on the connected cluster; each chunk stored here as it returns."""
    failures, refs = [], {}
    try:
        remote = ray.remote(num_cpus=threads, max_retries=2)(chunk_records)
        ordered = sorted(tasks, key=lambda t: -t.size)
        refs = {remote.remote(t, threads): t for t in ordered}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            task = refs[done[0]]
            try:
                records, frames = ray.get(done[0])
            except Exception as err:  # noqa: BLE001 - the policy's own error, reported as a worker's is
                cause = getattr(err, "cause", None) or err
                failures.append(f"{task.spec}: chunk {task.index}: {type(cause).__name__}: {cause}")
                log(f"error: {failures[-1]}")
            else:
                _cache(task).save(task.index, task.env_seed, task.size, records, frames)
            if bar is not None:
                bar.update(1)
    except BaseException:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    return failures


def fill_chunk_caches(
    tasks: Sequence[ChunkTask],
    workers: int,
    *,
    threads: int = 1,
    log: Callable[[str], None] = print,
    progress: bool = True,
    address: str | None = None,
) -> list[str]:
    """Run ``tasks`` on ``workers`` processes (``threads`` torch threads each), or with
    ``address`` as tasks of that Ray cluster, largest chunks first; the failures, one line each
    (``"<spec>: chunk <i>: <error>"``; the comparison after runs that chunk again and reports
    its policy's error as a serial run does)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if not tasks:
        return []
    n = min(workers, len(tasks))
    specs = sorted({t.spec for t in tasks})
    where = f"the Ray cluster at {address}" if address is not None else f"{n} worker processes"
    log(f"running {len(tasks)} chunks of {len(specs)} policies on {where}")
    bar = None
    if progress:  # a chunk takes seconds to minutes: a line for each one, in a log file too
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc="chunks", unit="chunk", mininterval=0.5)
    if address is not None:
        try:
            with ray_cluster(address) as ray:
                return _ray_chunks(ray, tasks, threads, log, bar)
        finally:
            if bar is not None:
                bar.close()
    failures = []
    context = multiprocessing.get_context("spawn")  # torch and fork do not mix
    pool = ProcessPoolExecutor(max_workers=n, mp_context=context, initializer=_start_worker, initargs=(threads,))
    try:
        futures = {pool.submit(run_chunk_task, t): t for t in sorted(tasks, key=lambda t: -t.size)}
        for future in as_completed(futures):
            task = futures[future]
            error = future.exception()
            if error is not None:
                failures.append(f"{task.spec}: chunk {task.index}: {type(error).__name__}: {error}")
                log(f"error: {failures[-1]}")
            if bar is not None:
                bar.update(1)
    except BaseException:  # Ctrl-C or SIGTERM (terminate_raises): stop the workers, keep the finished chunks
        workers_now = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in workers_now:
            process.terminate()
        raise
    finally:
        if bar is not None:
            bar.close()
    pool.shutdown(wait=True)
    return failures


def run_missing_chunks(
    specs: Sequence,
    sets_and_folders: Sequence[tuple[Any, Path]],
    workers: int,
    *,
    threads: int = 1,
    log: Callable[[str], None] = print,
    progress: bool = True,
    address: str | None = None,
) -> list[str]:
    """``missing_chunks`` of every ``(eval_set, chunk folder)`` pair, run by ``fill_chunk_caches``
    on one pool (or the Ray cluster at ``address``); its failures."""
    tasks = [t for eval_set, folder in sets_and_folders for t in missing_chunks(specs, eval_set, folder)]
    return fill_chunk_caches(tasks, workers, threads=threads, log=log, progress=progress, address=address)


__all__ = [
    "ChunkTask",
    "chunk_records",
    "fill_chunk_caches",
    "missing_chunks",
    "ray_cluster",
    "run_chunk_task",
    "run_missing_chunks",
]
