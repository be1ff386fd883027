"""Render chunks in parallel on one machine, in worker processes started with ``spawn``.

For machines without Ray (``rainify render JOB --backend local --workers N``). Each worker
is a fresh interpreter (``multiprocessing.get_context("spawn")``; never ``fork``, which
would copy a GL context or driver threads into the child, docs/design.md §8) that renders whole
chunks with ``run_job`` and so holds one GL context for its lifetime.

The driver hands each chunk to one named worker, so it always knows which chunk a worker
held when it died: a chunk whose worker raised or was killed is handed out again, up to
``max_retries`` times, to a fresh worker. Ctrl-C (SIGINT) reaches the workers (they share
the terminal's process group, and the driver forwards it to any that missed it); each
stops its current frame, which the pipeline discards, and finished frames stay on disk
with their manifest records, so a re-run resumes. SIGTERM and SIGHUP to the driver do the
same (``compositor._signals``); a driver killed outright (SIGKILL) takes its workers with it
(``compositor._process.exit_with_parent``).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import signal
import time
import traceback
from collections import deque
from dataclasses import dataclass, field

from ..errors import RainifyError, SettingsError
from ._worker import ChunkResult, render_chunk
from .framespec import chunk_frames, format_frame_spec

#: Seconds the driver waits, after Ctrl-C, for workers to stop by themselves before it
#: forwards SIGINT, and then before it terminates them. Small against the "stops within a
#: second or two" promise of the CLI, large against the time a worker needs to discard
#: a half-written temporary file.
_INTERRUPT_GRACE_S = 0.5
_TERMINATE_GRACE_S = 3.0


@dataclass
class FarmResult:
    """What a (possibly distributed) render did.

    Attributes
    ----------
    frames_written, frames_skipped : list of int
        Frames rendered now / skipped as already done for the same settings, ascending.
    chunks : list of ChunkResult
        One per chunk, in frame order.
    seconds : float
        Wall-clock time of the whole render [s].
    retries : int or None
        Chunk attempts that failed and were handed out again (None: not known; Ray retries
        tasks itself).
    """

    frames_written: list[int] = field(default_factory=list)
    frames_skipped: list[int] = field(default_factory=list)
    chunks: list[ChunkResult] = field(default_factory=list)
    seconds: float = 0.0
    retries: int | None = 0

    @classmethod
    def from_chunks(cls, chunks: list[ChunkResult], seconds: float, retries: int | None) -> FarmResult:
        ordered = sorted(chunks, key=lambda c: c.frames[0] if c.frames else 0)
        return cls(
            frames_written=sorted(f for c in ordered for f in c.frames_written),
            frames_skipped=sorted(f for c in ordered for f in c.frames_skipped),
            chunks=ordered,
            seconds=seconds,
            retries=retries,
        )


#: Thread pools a worker sizes to its share of the cores: Mesa llvmpipe's rasteriser threads
#: (LP_NUM_THREADS, Mesa docs "Environment variables") and the BLAS/OpenMP pools numpy may use.
#: Each defaults to every core, so N workers would each start N-core pools and fight for them.
_THREAD_ENV = ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _limit_threads(threads: int) -> None:
    """Give this worker ``threads`` threads per pool, unless the user chose a size already.

    Must run before numpy or GL are loaded in the worker, which read these at start-up.
    """
    for name in _THREAD_ENV:
        os.environ.setdefault(name, str(threads))


def _worker_main(job, tasks, results, threads: int | None = None, parent_pid: int | None = None) -> None:
    """Body of one spawned worker: render the chunks handed to it until told to stop, or
    until the driver ``parent_pid`` goes away (SIGKILL, SIGTERM: no worker outlives it)."""
    from .._process import configure_malloc, exit_with_parent

    if parent_pid is not None:
        exit_with_parent(parent_pid)
    configure_malloc()  # this process is ours (spawned for the farm)
    if threads is not None:
        _limit_threads(threads)
    try:
        while True:
            item = tasks.get()
            if item is None:
                return
            index, frames = item
            try:
                results.put(("done", os.getpid(), index, render_chunk(job, frames)))
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # reported to the driver, which retries the chunk
                message = f"{type(exc).__name__}: {exc}"
                results.put(("error", os.getpid(), index, message, traceback.format_exc()))
    except KeyboardInterrupt:
        # The pipeline has discarded the frame in flight; leave without a traceback.
        return


class _Worker:
    def __init__(self, ctx, job, results, threads):
        self.tasks = ctx.Queue()
        self.process = ctx.Process(
            target=_worker_main, args=(job, self.tasks, results, threads, os.getpid()), daemon=True
        )
        self.process.start()
        self.current: int | None = None


def render_with_processes(
    job,
    frames: list[int],
    *,
    chunk_size: int,
    num_workers: int = 2,
    max_retries: int = 2,
    progress: bool = True,
) -> FarmResult:
    """Render ``frames`` of ``job`` as chunks on ``num_workers`` spawned processes.

    Parameters
    ----------
    job : compositor.settings.RenderJob
        The job; its output must be an image sequence (workers write separate frames).
    frames : list of int
        Output frame numbers to render.
    chunk_size : int
        Frames per chunk (the unit of work handed to a worker and retried).
    num_workers : int
        Worker processes, >= 1.
    max_retries : int
        Times a failed chunk is handed out again before the render fails.
    progress : bool
        Show a progress bar on stderr, advanced as chunks finish.

    Returns
    -------
    FarmResult

    Raises
    ------
    RainifyError
        The first user error a worker reported (bad input, bad settings).
    RuntimeError
        A chunk that failed ``max_retries + 1`` times, with the worker's traceback.
    KeyboardInterrupt
        On Ctrl-C, after the workers stopped.
    """
    if isinstance(num_workers, bool) or not isinstance(num_workers, int) or num_workers < 1:
        raise SettingsError(f"--workers must be a positive integer, got {num_workers!r}")
    if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
        raise SettingsError(f"max_retries must be a non-negative integer, got {max_retries!r}")
    chunks = chunk_frames(frames, chunk_size)
    t0 = time.perf_counter()
    if not chunks:
        return FarmResult()
    ctx = multiprocessing.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // num_workers)
    results = ctx.Queue()
    pending = deque(range(len(chunks)))
    attempts = [0] * len(chunks)
    finished: dict[int, ChunkResult] = {}
    retries = 0
    idle_deaths = 0
    workers: list[_Worker] = []
    bar = _progress_bar(sum(len(c) for c in chunks), progress)

    def fail(index: int, message: str, tb: str = "") -> None:
        nonlocal retries
        attempts[index] += 1
        if attempts[index] > max_retries:
            raise RuntimeError(
                f"frames {format_frame_spec(chunks[index])} failed {attempts[index]} times; last error: "
                f"{message}\n{tb}".rstrip()
            )
        retries += 1
        pending.appendleft(index)

    try:
        for _ in range(min(num_workers, len(chunks))):
            workers.append(_Worker(ctx, job, results, threads))
        while len(finished) < len(chunks):
            for w in workers:
                if w.current is None and pending and w.process.is_alive():
                    w.current = pending.popleft()
                    w.tasks.put((w.current, chunks[w.current]))
            try:
                message = results.get(timeout=0.2)
            except queue.Empty:
                message = None
            if message is not None:
                kind, pid, index = message[:3]
                worker = next((w for w in workers if w.process.pid == pid), None)
                if worker is not None and worker.current == index:
                    worker.current = None
                if kind == "done":
                    chunk_result: ChunkResult = message[3]
                    if chunk_result.user_error is not None:
                        raise RainifyError(chunk_result.user_error)
                    finished[index] = chunk_result
                    bar.update(len(chunks[index]))
                else:
                    fail(index, message[3], message[4])
                continue
            # No message for a while: look for workers that died holding a chunk.
            for i, w in enumerate(workers):
                if w.process.exitcode is None:
                    continue
                if w.current is not None:
                    lost, w.current = w.current, None
                    fail(lost, f"worker process {w.process.pid} exited with code {w.process.exitcode}")
                elif pending:
                    idle_deaths += 1
                    if idle_deaths > max_retries + num_workers:
                        raise RuntimeError(
                            f"rainify worker processes keep exiting before taking work "
                            f"(last exit code {w.process.exitcode})"
                        )
                if pending:
                    workers[i] = _Worker(ctx, job, results, threads)
        for w in workers:
            with contextlib.suppress(Exception):
                w.tasks.put(None)
        for w in workers:
            w.process.join(timeout=_TERMINATE_GRACE_S)
    except BaseException:
        _stop_workers(workers)
        raise
    finally:
        bar.close()
        for w in workers:
            if w.process.is_alive():
                w.process.terminate()
                w.process.join(timeout=_TERMINATE_GRACE_S)
    return FarmResult.from_chunks(list(finished.values()), time.perf_counter() - t0, retries)


def _stop_workers(workers: list[_Worker]) -> None:
    """Stop workers after Ctrl-C or an error: let them stop, then SIGINT, then SIGTERM."""
    deadline = time.monotonic() + _INTERRUPT_GRACE_S
    for w in workers:
        w.process.join(timeout=max(0.0, deadline - time.monotonic()))
    for w in workers:
        if w.process.is_alive() and w.process.pid is not None:
            with contextlib.suppress(OSError):
                os.kill(w.process.pid, signal.SIGINT)
    deadline = time.monotonic() + _TERMINATE_GRACE_S
    for w in workers:
        w.process.join(timeout=max(0.0, deadline - time.monotonic()))
    for w in workers:
        if w.process.is_alive():
            w.process.terminate()
            w.process.join(timeout=_TERMINATE_GRACE_S)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="rainify", leave=False)
