"""Chunks of a resumable evaluation run in several worker processes (``compare --workers N``).

With a set whose chunks are independent (``chunk_policy_seeds``: suite v2), a chunk's records
depend only on the policy, the world, the chunk's seed and its size (``evaluation.chunks``).
``fill_chunk_caches`` runs every chunk that is not yet in a comparison's chunk folder on
``workers`` processes, one task per chunk, and stores each one as it finishes (atomically, as a
serial run does). The comparison that follows loads them all and writes its tables from them,
so the tables equal a serial run's on the same CPU; a kill keeps the finished chunks and a rerun
runs only the others.

Only policies named by a spec (a planner, a shipped policy, a checkpoint path) can go to a
worker, which prepares the same spec in the same world; a module handed over in Python has no
fingerprint and runs in the calling process as before.
"""

from __future__ import annotations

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


def _start_worker(threads: int) -> None:
    import warnings

    import torch

    from bearingrl.processes import die_with_parent

    die_with_parent()  # a killed compare leaves no worker behind

    torch.set_num_threads(max(1, int(threads)))
    warnings.filterwarnings("ignore", message=".*runs outside the world it was trained on.*")


def run_chunk_task(task: ChunkTask) -> int:
    """Run one chunk and store it in its folder (a chunk already there is kept); the env steps
    it ran. ``PolicyError`` when the policy misbehaves, as in a serial run."""
    from bearingrl.evaluation.chunks import ChunkCache
    from bearingrl.evaluation.evaluator import run_chunk
    from bearingrl.evaluation.policy_spec import prepare_policy

    key = (task.spec, json.dumps(to_dict(task.env), sort_keys=True, default=str))
    if key not in _PREPARED:
        _PREPARED[key] = prepare_policy(task.spec, task.env)
    prepared = _PREPARED[key]
    cache = ChunkCache(task.folder, prepared.slug, prepared.label, prepared.fingerprint, prepared.env_config)
    if cache.load(task.index, task.env_seed, task.size, task.frames) is None:
        records, frames = run_chunk(prepared, task.env_seed, task.size, task.frames)
        cache.save(task.index, task.env_seed, task.size, records, frames)
    return task.size * prepared.env_config.horizon


def fill_chunk_caches(
    tasks: Sequence[ChunkTask],
    workers: int,
    *,
    threads: int = 1,
    log: Callable[[str], None] = print,
    progress: bool = True,
) -> list[str]:
    """Run ``tasks`` on ``workers`` processes (``threads`` torch threads each), largest chunks
    first; the failures, one line each (``"<spec>: chunk <i>: <error>"``; the comparison after
    runs that chunk again and reports its policy's error as a serial run does)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if not tasks:
        return []
    n = min(workers, len(tasks))
    specs = sorted({t.spec for t in tasks})
    log(f"running {len(tasks)} chunks of {len(specs)} policies on {n} worker processes")
    bar = None
    if progress:  # a chunk takes seconds to minutes: a line for each one, in a log file too
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc="chunks", unit="chunk", mininterval=0.5)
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
) -> list[str]:
    """``missing_chunks`` of every ``(eval_set, chunk folder)`` pair, run by ``fill_chunk_caches``
    on one pool; its failures."""
    tasks = [t for eval_set, folder in sets_and_folders for t in missing_chunks(specs, eval_set, folder)]
    return fill_chunk_caches(tasks, workers, threads=threads, log=log, progress=progress)


__all__ = ["ChunkTask", "fill_chunk_caches", "missing_chunks", "run_chunk_task", "run_missing_chunks"]
