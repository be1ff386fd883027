"""Frames per second against the number of worker processes (the benchmark's scaling figure)."""

from __future__ import annotations

import os
import shutil
import tempfile
import time

from ..settings import RenderJob


def _sequence_output(job: RenderJob, folder: str, name: str) -> str:
    """An image-sequence output in ``folder`` with the job's format (EXR for a video output)."""
    from .. import io

    if io.is_pattern(job.output):
        return os.path.join(folder, os.path.basename(job.output))
    return os.path.join(folder, f"{name}.####.exr")


def measure_scaling(
    job: RenderJob, frames: list[int], workers: tuple[int, ...] = (1, 2), *, chunk_size: int | None = None
) -> dict:
    """Render ``frames`` with each worker count and report throughput and speed-up.

    Every run renders into a fresh temporary folder (so no frame is skipped as already
    done) with the local spawn backend, including the 1-worker run, so every count pays the
    same start-up (interpreter, scene loading, GL context) and the speed-up compares like
    with like. Temporary outputs are deleted.

    Parameters
    ----------
    job : RenderJob
        The job; its output is replaced by a temporary image sequence.
    frames : list of int
        Output frame numbers rendered by every run.
    workers : tuple of int
        Worker counts to measure, e.g. ``(1, 2)``.
    chunk_size : int, optional
        Frames per chunk; default ``ceil(len(frames) / n_workers)`` (one chunk per worker,
        the least scheduling overhead).

    Returns
    -------
    dict
        ``{"n_frames": int, "cpu_count": int, "runs": [{"workers": n, "seconds": s,
        "frames_per_s": f, "speedup": f / f_1}, ...]}``; ``speedup`` is relative to the first
        worker count in ``workers``.
    """
    from .local_backend import render_with_processes

    frames = sorted(set(frames))
    runs = []
    for n in workers:
        folder = tempfile.mkdtemp(prefix="rainify-scaling-")
        try:
            run_job = job.replace(
                output=_sequence_output(job, folder, "beauty"),
                aov=None,
                export_particles=None,
                progress=False,
            )
            size = chunk_size or max(1, -(-len(frames) // n))
            t0 = time.perf_counter()
            result = render_with_processes(run_job, frames, chunk_size=size, num_workers=n, progress=False)
            seconds = time.perf_counter() - t0
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        if sorted(result.frames_written) != frames:
            raise RuntimeError(
                f"scaling run with {n} workers wrote {len(result.frames_written)} of {len(frames)} frames"
            )
        runs.append({"workers": n, "seconds": seconds, "frames_per_s": len(frames) / seconds})
    base = runs[0]["frames_per_s"] if runs else 1.0
    for run in runs:
        run["speedup"] = run["frames_per_s"] / base
    return {"n_frames": len(frames), "cpu_count": os.cpu_count(), "runs": runs}
