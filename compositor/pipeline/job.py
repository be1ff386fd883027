"""The job around the frames: ``render`` streams them, ``run_job`` writes every output,
``render_preview`` one still.

Time: frame number k is exposed from ``t_open = k / fps`` for ``exposure_s`` seconds, so
the same frame number gets the same rain in every chunk of a farm job.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .._signals import install_stop_handlers, restore_handlers
from ..errors import InputError, RainifyWarning, SettingsError
from ..settings import RenderJob
from .frame import FrameRenderer, RenderedFrame
from .outputs import (
    check_exports,
    export_paths,
    open_exports,
    output_colour,
    refuse_partial_single_file_exports,
    write_exports,
)
from .scene import Scene


def render(
    job_or_scene: RenderJob | Scene, frames: Sequence[int] | None = None, *, layers: bool = True
) -> Iterator[RenderedFrame]:
    """Render frames one at a time (streaming), yielding :class:`RenderedFrame`.

    While a frame is drawn and handed to the caller, a worker thread prepares the next one
    (:meth:`FrameRenderer.prepare`); the frames are the same as rendered one by one.

    Parameters
    ----------
    job_or_scene : RenderJob or Scene
    frames : sequence of int, optional
        Output frame numbers; default all (or ``job.frames``).
    layers : bool
        Read the rain and splash passes back into ``RenderedFrame.layers``; False leaves
        them on the GL side and yields the beauty only (the same, to float32 rounding),
        as ``run_job`` does unless the passes are written (``--aov``).
    """
    if not isinstance(job_or_scene, Scene):
        _start_loading_kernels(job_or_scene)
    scene = job_or_scene if isinstance(job_or_scene, Scene) else Scene.load(job_or_scene)
    numbers = _select_frames(scene, frames)
    _warn_notices(scene, stacklevel=3)
    yield from _stream(
        scene,
        numbers,
        scene.source.iter_frames,
        lambda r, k, bg, inputs: r.render(k, bg, inputs, layers=layers),
    )


def _warn_notices(scene: Scene, stacklevel: int) -> None:
    """The scene's notices (e.g. depth holes) as RainifyWarnings, once per render."""
    for notice in scene.notices:
        warnings.warn(RainifyWarning(notice), stacklevel=stacklevel)


def _stream(scene: Scene, numbers: list[int], read, draw) -> Iterator:
    """``draw(renderer, number, plate, inputs)`` for each frame, plates from ``read(indices)``.

    One worker thread prepares frame i + 1 (numpy: streak geometry, splash simulation) while
    this thread draws, composites and hands frame i to the caller (GL, encoding).
    """
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rainify-prepare")
    if numbers and scene.job.splashes and scene.labels is not None and not scene.camera_moves:
        # the first frame's scene geometry (normals and areas: ~0.35 s at 1080p, what its
        # splash simulator starts with) is built on the worker while this thread sets up the GL
        # (a moving camera's simulator starts from frame 0's and builds the others as it goes)
        pool.submit(scene.geometry, scene.index_of(numbers[0]))
    try:
        renderer = FrameRenderer(scene)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    try:
        indices = [scene.index_of(k) for k in numbers]
        pending = pool.submit(renderer.prepare, numbers[0]) if numbers else None
        frames = zip(read(indices), numbers, strict=True)
        for i, ((_index, background), number) in enumerate(frames):
            inputs = pending.result()
            pending = pool.submit(renderer.prepare, numbers[i + 1]) if i + 1 < len(numbers) else None
            result = draw(renderer, number, background, inputs)
            del background, inputs  # neither is held while the caller has the frame
            yield result
            del result  # nor the frame while the next one is rendered
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        renderer.release()


def _start_loading_kernels(job: RenderJob) -> None:
    """Load the render kernels' cached machine code on a thread while the scene's inputs are
    read (``compositor._numba.start_loading_kernels``); their modules are imported here first,
    on this thread. A job with neither streaks nor splashes calls none of them."""
    if not (job.streaks or (job.splashes and job.mask is not None)):
        return
    import compositor.gl._copies  # noqa: F401
    import compositor.gl._cpu_composite  # noqa: F401
    import compositor.gl._occlusion  # noqa: F401
    import compositor.gl._paths  # noqa: F401
    import compositor.gl._raster  # noqa: F401
    import compositor.impacts._kernels  # noqa: F401
    import compositor.io._hole_lines  # noqa: F401
    import compositor.scene._normals  # noqa: F401
    import compositor.splash._sampler_kernels  # noqa: F401

    from .._numba import start_loading_kernels

    start_loading_kernels()


def _select_frames(scene: Scene, frames: Sequence[int] | None) -> list[int]:
    if frames is None and scene.job.frames:
        from ..farm.framespec import parse_frame_spec

        try:
            frames = parse_frame_spec(scene.job.frames)
        except SettingsError as exc:
            raise SettingsError(f"--frames: {exc}") from None
    if frames is None:
        scene.check_depth_covers(scene.frame_numbers)
        return list(scene.frame_numbers)
    available = set(scene.frame_numbers)
    outside = [k for k in frames if k not in available]
    if outside:
        raise SettingsError(
            f"--frames: frame {outside[0]} is outside the input's frames "
            f"{scene.frame_numbers[0]}-{scene.frame_numbers[-1]}"
        )
    scene.check_depth_covers(frames)
    return list(frames)


@dataclass
class JobResult:
    """What ``run_job`` did."""

    frames_written: list[int] = field(default_factory=list)
    frames_skipped: list[int] = field(default_factory=list)
    output: str = ""


def _is_sequence(path: str) -> bool:
    from ..io import is_pattern

    return is_pattern(path)


def _frame_path(pattern: str, number: int) -> str:
    from ..io import parse_pattern

    return parse_pattern(pattern).format(number)


def run_job(
    job: RenderJob, *, frames: Sequence[int] | None = None, progress: bool | None = None
) -> JobResult:
    """Render ``job`` in this process and write its outputs (docs/design.md §9).

    Sequences are written frame by frame, atomically, and frames already written for the same
    pixel settings are skipped; a video is written to a temporary file renamed into place at
    the end (removed if the job fails or is interrupted). Inputs are never overwritten.
    """
    from .. import io
    from ..farm.manifest import FrameManifest

    _refuse_overwriting_inputs(job)
    check_exports(job)
    _start_loading_kernels(job)
    scene = Scene.load(job)
    numbers = _select_frames(scene, frames)
    show = job.progress if progress is None else progress
    result = JobResult(output=job.output)
    settings_hash = job.pixel_hash()
    sequence_out = _is_sequence(job.output)
    manifest = FrameManifest(job.output) if sequence_out else None
    aov_manifest = FrameManifest(job.aov) if job.aov else None
    export_manifests = [(p, FrameManifest(p)) for p in export_paths(job) if _is_sequence(p)]
    todo = []
    for k in numbers:
        done = manifest is not None and manifest.is_done(k, settings_hash, [_frame_path(job.output, k)])
        if done and aov_manifest is not None:
            done = aov_manifest.is_done(k, settings_hash, [_frame_path(job.aov, k)])
        for pattern, export_manifest in export_manifests:
            done = done and export_manifest.is_done(k, settings_hash, [_frame_path(pattern, k)])
        (result.frames_skipped if done else todo).append(k)
    if not todo:
        return result
    audio_from = job.input if not sequence_out and scene.source.has_audio else None
    audio_span_s = _audio_span_s(scene, todo) if audio_from else None
    if audio_span_s == ():
        audio_from, audio_span_s = None, None
    refuse_partial_single_file_exports(job, scene, todo)
    out_transfer, out_colorspace = output_colour(job, scene)
    colour_tags = None
    if out_colorspace is not None:  # a video says which curve and primaries its codes are in
        from ..io._colour import video_colour_tags

        flag = "--output-colorspace" if job.output_colorspace else "--colorspace"
        colour_tags = video_colour_tags(out_colorspace, flag)
    sink = io.open_sink(
        job.output,
        width=scene.source.width,
        height=scene.source.height,
        fps=scene.source.fps_fraction,
        codec=job.codec,
        crf=job.crf,
        audio_from=audio_from,
        audio_span_s=audio_span_s,
        transfer=out_transfer,
        protect=_inputs(job),
        colour_tags=colour_tags,
    )
    if out_colorspace is not None:
        from ..io._colour import ColourManagedSink

        sink = ColourManagedSink(sink, out_colorspace)
    for extra in (job.aov, job.export_particles, job.export_splashes):
        folder = os.path.dirname(os.path.abspath(extra)) if extra else None
        if folder and not os.path.isdir(folder):
            try:
                os.makedirs(folder, exist_ok=True)
            except OSError as exc:
                sink.abort()
                raise InputError(extra, f"cannot create its folder ({exc.strerror})") from None
    exports = open_exports(job, scene, sink)
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="frame", desc="rainify", leave=False, dynamic_ncols=True)
    previous = install_stop_handlers()  # SIGTERM and SIGHUP stop a render like Ctrl-C
    try:
        for frame in _job_frames(scene, todo, job, sink):
            if frame.beauty is None:
                sink.write_codes(frame.codes, frame.number)
            else:
                sink.write(frame.beauty, frame.number)
            if job.aov:
                from ..io._aov import filled_depth, write_aov_exr

                write_aov_exr(
                    _frame_path(job.aov, frame.number),
                    frame.beauty,
                    frame.layers,
                    filled_depth(scene.depth.for_index(scene.index_of(frame.number))),
                    parts=job.aov_parts,
                    precision=job.aov_precision,
                    fps=scene.source.fps_fraction,
                )
                aov_manifest.mark_done(frame.number, settings_hash, [_frame_path(job.aov, frame.number)])
            if manifest is not None:
                manifest.mark_done(frame.number, settings_hash, [_frame_path(job.output, frame.number)])
            write_exports(exports, frame, scene, settings_hash)
            result.frames_written.append(frame.number)
            del frame  # not held while the next frame is rendered (its layers are 100 MB at 1080p)
            if bar is not None:
                bar.update(1)
        sink.close()
        for export, _ in exports:
            export.close()
    except BaseException:
        sink.abort()
        for export, _ in exports:
            export.abort()
        raise
    finally:
        restore_handlers(previous)
        if bar is not None:
            bar.close()
    return result


def _audio_span_s(scene: Scene, numbers: list[int]):
    """The span of the input's audio that goes with ``numbers`` (``compositor.io.audio_span_s``)."""
    from ..farm.framespec import format_frame_spec
    from ..io import audio_span_s

    indices = [scene.index_of(k) for k in numbers]
    what = f"--frames {format_frame_spec(numbers)}"
    return audio_span_s(indices, scene.source.n_frames, scene.fps, scene.source.start_s, what)


@dataclass
class _JobFrame:
    """A frame of ``run_job``: the beauty (with the passes when ``--aov`` writes them), or
    only the plate-encoded codes."""

    number: int
    beauty: np.ndarray | None
    layers: dict
    particles: object
    codes: np.ndarray | None = None
    splash_events: object = None


def _job_frames(scene: Scene, numbers: list[int], job: RenderJob, sink) -> Iterator[_JobFrame]:
    """The frames ``run_job`` writes. The passes are read back only when they are written
    (``--aov``). A video plate going into a video of the same transfer is composited from
    its code values to code values (``FrameRenderer.render_codes``): no float plate, no
    float beauty, one 8-bit read-back."""
    _warn_notices(scene, stacklevel=4)
    codes_out = (
        not job.aov
        and getattr(scene.source, "has_codes", False)
        and hasattr(sink, "write_codes")
        and getattr(sink, "transfer", None) == scene.source.transfer
    )
    if codes_out:
        transfer, dtype = scene.source.transfer, sink.code_dtype

        def draw_codes(renderer, number, codes, inputs):
            out = renderer.render_codes(number, codes, inputs, transfer=transfer, dtype=dtype)
            return _JobFrame(number, None, {}, inputs.particles, out, inputs.splash_events)

        yield from _stream(scene, numbers, scene.source.iter_codes, draw_codes)
        return

    def draw_linear(renderer, number, background, inputs):
        f = renderer.render(number, background, inputs, layers=bool(job.aov))
        return _JobFrame(number, f.beauty, f.layers, f.particles, splash_events=f.splash_events)

    yield from _stream(scene, numbers, scene.source.iter_frames, draw_linear)


def _inputs(job: RenderJob) -> list[str]:
    return [p for p in (job.input, job.depth, job.mask, job.materials, job.env, job.drips, job.camera) if p]


def _refuse_overwriting_inputs(job: RenderJob) -> None:
    outputs = [p for p in (job.output, job.aov, job.export_particles, job.export_splashes) if p]
    for out in outputs:
        for inp in _inputs(job):
            if os.path.abspath(out) == os.path.abspath(inp):
                raise SettingsError(f"{out}: the output path is also an input; refusing to overwrite it")


def render_preview(job: RenderJob, frame_number: int, output: str) -> None:
    """Render one frame to a still image (``--preview FRAME -o still.png``)."""
    from .. import io

    _refuse_overwriting_inputs(job)
    scene = Scene.load(job)
    frame = next(render(scene, [frame_number]))
    out_colorspace = job.output_colorspace or job.colorspace
    if out_colorspace is not None:  # the still in the output's (or the plate's) colour space
        from ..io._colour import ColourProcessor, fast_transfer, resolve_colorspace, working_space
        from ..io._transfer import encode

        flag = "--output-colorspace" if job.output_colorspace else "--colorspace"
        fast = fast_transfer(out_colorspace, flag)
        if fast is not None:
            io.write_image(output, encode(frame.beauty, fast))
        else:
            processor = ColourProcessor(working_space(), resolve_colorspace(out_colorspace, flag))
            io.write_image(output, processor(frame.beauty))
        return
    transfer = "linear" if output.lower().endswith((".exr", ".hdr")) else "srgb"
    io.write_image(output, frame.beauty if transfer == "linear" else io.linear_to_srgb(frame.beauty))
