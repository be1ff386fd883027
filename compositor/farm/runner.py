"""Choose frames and a backend for a job, and run it (``rainify render``).

One process (``--backend local``, one worker) renders in this very process through
``run_job``; several local workers or Ray render chunks in other processes, which needs an
image-sequence output: frames from several processes cannot go into one video file
(render a sequence, then ``rainify assemble`` it).
"""

from __future__ import annotations

import math
import time

from ..errors import SettingsError
from ..settings import RenderJob
from .framespec import check_depth_covers, check_frames_in_range, parse_frame_spec
from .local_backend import FarmResult

BACKENDS = ("local", "ray")


def input_frame_numbers(job: RenderJob) -> list[int]:
    """Output frame numbers the job's input provides.

    ``start_frame + index`` for a video, the sequence's own numbers for an image sequence
    (the same rule as the pipeline's ``Scene``).
    """
    from .. import io

    source = io.open_source(job.input, transfer=job.transfer, colorspace=job.colorspace)
    try:
        numbers = getattr(source, "frame_numbers", None)
        if numbers:
            return [int(k) for k in numbers]
        return [job.start_frame + i for i in range(int(source.n_frames))]
    finally:
        close = getattr(source, "close", None)
        if callable(close):
            close()


def _check_depth_length(job: RenderJob, frames: list[int], available: list[int]) -> None:
    """A depth or mask sequence too short for ``frames``, found before any worker starts (the workers
    would each find it only for their own chunks, after others had rendered)."""
    import os

    from .. import io

    for path, what in ((job.depth, "depth"), (job.mask, "mask")):  # the mask: a per-frame sequence too
        if not path or os.path.isfile(path) or not io.is_pattern(path):
            continue
        numbers, _files = io.find_sequence(path, what)
        check_depth_covers(frames, available, len(numbers), path, what=what)


def default_chunk_size(n_frames: int, workers: int) -> int:
    """Frames per chunk when none is given: about four chunks per worker.

    Several chunks per worker balance the load (the last chunks finish together) while each
    chunk stays long against a worker's set-up (scene loading, streak database).
    """
    return max(1, math.ceil(n_frames / (4 * max(1, workers))))


def render_frames(
    job: RenderJob,
    frames: list[int] | None = None,
    *,
    backend: str = "local",
    workers: int = 1,
    chunk_size: int | None = None,
    address: str | None = None,
    max_retries: int = 2,
    progress: bool | None = None,
) -> FarmResult:
    """Render ``frames`` of ``job`` with the chosen backend.

    Parameters
    ----------
    job : RenderJob
    frames : list of int, optional
        Output frame numbers; default ``job.frames`` or every input frame.
    backend : {"local", "ray"}
    workers : int
        Local worker processes (1 = render in this process), or CPUs of a local Ray instance.
    chunk_size : int, optional
        Frames per chunk; default :func:`default_chunk_size`.
    address : str, optional
        Ray cluster address (``--backend ray`` only).
    max_retries : int
        Times a failed chunk is tried again.
    progress : bool, optional
        Progress bar; default ``job.progress``.

    Returns
    -------
    FarmResult
    """
    if backend not in BACKENDS:
        raise SettingsError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise SettingsError(f"--workers must be a positive integer, got {workers!r}")
    if address is not None and backend != "ray":
        raise SettingsError("--address is for --backend ray")
    show = job.progress if progress is None else progress
    if frames is None and job.frames:
        frames = parse_frame_spec(job.frames)

    if backend == "local" and workers == 1:
        from ..pipeline import run_job

        if frames is not None:  # name every missing frame, before any rendering starts
            check_frames_in_range(frames, input_frame_numbers(job), source=job.input)

        t0 = time.perf_counter()
        result = run_job(job, frames=frames, progress=show)
        return FarmResult(
            frames_written=sorted(result.frames_written),
            frames_skipped=sorted(result.frames_skipped),
            seconds=time.perf_counter() - t0,
        )

    from .. import io

    if not io.is_pattern(job.output):
        raise SettingsError(
            f"{job.output}: several workers need an image-sequence output (e.g. out.####.exr); "
            "render the sequence, then `rainify assemble` it into a video"
        )
    available = input_frame_numbers(job)
    if frames is None:
        frames = available
    check_frames_in_range(frames, available, source=job.input)
    _check_depth_length(job, frames, available)
    size = chunk_size if chunk_size is not None else default_chunk_size(len(frames), workers)
    if backend == "ray":
        from .ray_backend import render_with_ray

        return render_with_ray(
            job,
            frames,
            chunk_size=size,
            address=address,
            num_workers=workers,
            max_retries=max_retries,
            progress=show,
        )
    from .local_backend import render_with_processes

    return render_with_processes(
        job, frames, chunk_size=size, num_workers=workers, max_retries=max_retries, progress=show
    )
