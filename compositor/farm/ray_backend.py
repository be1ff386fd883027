"""Render chunks on a Ray cluster (``rainify render JOB --backend ray [--address ADDR]``).

Ray (an optional extra: ``pip install 'rainify[ray]'``) schedules each chunk as a task on
a worker process. Ray workers are separate interpreters started by the raylet, not forks
of the driver, so each holds its own GL context (docs/design.md §8); the driver imports neither
GL nor the pipeline. Every worker reads the job's inputs from their paths, so on a cluster
the inputs and the output folder must be on a path every node sees (a shared file system)
and rainify must be installed on every node. A task that raises or whose worker dies is
retried by Ray (``max_retries``); user errors (bad input or settings) are returned, not
raised, so they fail at once instead of being retried.
"""

from __future__ import annotations

import logging
import os
import time

from ..errors import RainifyError, SettingsError
from ._worker import ChunkResult, render_chunk
from .framespec import chunk_frames
from .local_backend import FarmResult, _progress_bar


def _import_ray():
    try:
        import ray
    except ImportError:
        raise SettingsError(
            "--backend ray needs Ray: pip install 'rainify[ray]' (or use --backend local --workers N)"
        ) from None
    return ray


def _package_root() -> str:
    """The folder holding the ``compositor`` package, for workers of a local Ray instance."""
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def render_with_ray(
    job,
    frames: list[int],
    *,
    chunk_size: int,
    address: str | None = None,
    num_workers: int = 2,
    max_retries: int = 2,
    progress: bool = True,
) -> FarmResult:
    """Render ``frames`` of ``job`` as Ray tasks, one chunk per task.

    Parameters
    ----------
    job : compositor.settings.RenderJob
        The job; its output must be an image sequence on a path every worker can write.
    frames : list of int
        Output frame numbers.
    chunk_size : int
        Frames per task.
    address : str, optional
        Address of a running Ray cluster (``ray://host:10001``, ``host:6379`` or ``auto``).
        None starts a local Ray instance with ``num_workers`` CPUs (and shuts it down at the
        end), unless Ray is already initialised in this process, which is then used as is.
    num_workers : int
        CPUs of the local instance (ignored with ``address``); each task asks for one CPU,
        so this is how many chunks run at once.
    max_retries : int
        Ray retries of a task that raised or whose worker died.
    progress : bool
        Show a progress bar on stderr, advanced as chunks finish.

    Returns
    -------
    FarmResult

    Raises
    ------
    SettingsError
        Ray not installed, bad ``num_workers``.
    RainifyError
        The first user error a task reported.
    """
    if isinstance(num_workers, bool) or not isinstance(num_workers, int) or num_workers < 1:
        raise SettingsError(f"--workers must be a positive integer, got {num_workers!r}")
    chunks = chunk_frames(frames, chunk_size)
    if not chunks:
        return FarmResult()
    ray = _import_ray()
    started_here = False
    if not ray.is_initialized():
        if address is None:
            ray.init(
                num_cpus=num_workers,
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
                # Workers of a local instance find the package where the driver found it.
                runtime_env={"env_vars": _worker_env()},
            )
        else:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        started_here = True
    t0 = time.perf_counter()
    task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(render_chunk)
    bar = _progress_bar(sum(len(c) for c in chunks), progress)
    futures = {task.remote(job, chunk): i for i, chunk in enumerate(chunks)}
    finished: list[ChunkResult] = []
    waiting = list(futures)
    try:
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1, timeout=0.5)
            for ref in ready:
                result: ChunkResult = ray.get(ref)
                if result.user_error is not None:
                    raise RainifyError(result.user_error)
                finished.append(result)
                bar.update(len(result.frames))
    except BaseException:
        # Cancel only the tasks still running. Cancelling a task that has already failed
        # races Ray's own completion of it and aborts the driver (Ray 2.61,
        # task_manager.cc "Tried to complete task that was not pending"), so finished
        # references are left alone.
        unfinished = waiting
        if unfinished:
            _, unfinished = ray.wait(unfinished, num_returns=len(unfinished), timeout=0)
        for ref in unfinished:
            try:
                ray.cancel(ref)
            except Exception:  # noqa: BLE001 - it finished meanwhile; nothing to cancel
                pass
        raise
    finally:
        bar.close()
        if started_here:
            ray.shutdown()
    return FarmResult.from_chunks(finished, time.perf_counter() - t0, retries=None)


def _worker_env() -> dict[str, str]:
    """Environment of local Ray workers: the package on PYTHONPATH, and RAINIFY_* settings."""
    env = {k: v for k, v in os.environ.items() if k.startswith("RAINIFY_")}
    env["PYTHONPATH"] = _pythonpath_with(_package_root())
    return env


def _pythonpath_with(path: str) -> str:
    current = os.environ.get("PYTHONPATH", "")
    parts = [p for p in current.split(os.pathsep) if p]
    if path not in parts:
        parts.insert(0, path)
    return os.pathsep.join(parts)
