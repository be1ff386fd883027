"""Render farms and scale-out (docs/design.md §9): frame specs, per-frame manifest, job files, backends.

``rainify render JOB.toml --frames SPEC`` renders a chunk of a job; frames are written
atomically and recorded in a :class:`FrameManifest`, so re-runs skip finished frames;
chunks run in this process, in spawned local workers, or on a Ray cluster.
"""

from .framespec import check_frames_in_range, chunk_frames, format_frame_spec, parse_frame_spec
from .jobfile import load_job_file, write_job_file
from .local_backend import FarmResult, render_with_processes
from .manifest import FrameManifest
from .runner import render_frames
from .scaling import measure_scaling

__all__ = [
    "FarmResult",
    "FrameManifest",
    "check_frames_in_range",
    "chunk_frames",
    "format_frame_spec",
    "load_job_file",
    "measure_scaling",
    "parse_frame_spec",
    "render_frames",
    "render_with_processes",
    "write_job_file",
]
