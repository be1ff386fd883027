"""What one worker process does with one chunk: the code shared by every backend.

Kept free of GL and of the pipeline at import time, so a driver process (the CLI, a Ray
driver, a benchmark) imports it without creating a GL context: ``compositor.pipeline`` is
imported inside :func:`render_chunk`, which runs only in worker processes (docs/design.md §8: one
GL context per process, workers started with spawn, never fork).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

#: Fault injection for the retry tests of the backends (and for trying a farm set-up):
#: ``RAINIFY_FARM_FAULT=raise:MARKER`` or ``exit:MARKER`` makes the first chunk task that
#: manages to create the file MARKER raise RuntimeError, or kill its worker process
#: (``os._exit(3)``, like an out-of-memory kill), before rendering. Exactly one task of a
#: render fails that way, so a backend that retries finishes the render anyway.
FAULT_ENV = "RAINIFY_FARM_FAULT"


@dataclass
class ChunkResult:
    """Outcome of one chunk in one worker.

    Attributes
    ----------
    frames : list of int
        The chunk's frames.
    frames_written : list of int
        Frames rendered and written by this task.
    frames_skipped : list of int
        Frames the manifest showed as already done for the same settings.
    pid : int
        The worker's process id (to show that chunks ran in other processes).
    user_error : str or None
        Message of a :class:`~compositor.errors.RainifyError` (not retried: the same input
        fails the same way again); None on success.
    """

    frames: list[int]
    frames_written: list[int] = field(default_factory=list)
    frames_skipped: list[int] = field(default_factory=list)
    pid: int = 0
    user_error: str | None = None


def render_chunk(job, frames: list[int]) -> ChunkResult:
    """Render ``frames`` of ``job`` in this process with ``run_job`` and report what happened.

    Parameters
    ----------
    job : compositor.settings.RenderJob
        The job (its output must be an image sequence when chunks run in parallel).
    frames : list of int
        Output frame numbers of this chunk.

    Returns
    -------
    ChunkResult
        User errors are returned in ``user_error`` rather than raised; any other exception
        propagates so the backend can retry the chunk.
    """
    from ..errors import RainifyError
    from ..pipeline import run_job

    _maybe_inject_fault()
    result = ChunkResult(frames=list(frames), pid=os.getpid())
    try:
        job_result = run_job(job, frames=list(frames), progress=False)
    except RainifyError as exc:
        result.user_error = str(exc)
        return result
    result.frames_written = [int(f) for f in job_result.frames_written]
    result.frames_skipped = [int(f) for f in job_result.frames_skipped]
    return result


def _maybe_inject_fault() -> None:
    spec = os.environ.get(FAULT_ENV)
    if not spec or ":" not in spec:
        return
    mode, marker = spec.split(":", 1)
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.write(fd, f"{os.getpid()}\n".encode())
    os.close(fd)
    if mode == "exit":
        os._exit(3)
    raise RuntimeError(f"{FAULT_ENV}: injected failure in process {os.getpid()}")
