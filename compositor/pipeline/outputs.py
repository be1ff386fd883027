"""The job's outputs beside the frames: the output colour, particle and splash-event exports."""

from __future__ import annotations

from ..errors import SettingsError
from ..settings import RenderJob
from .scene import Scene


def output_colour(job: RenderJob, scene: Scene) -> tuple[str, str | None]:
    """(transfer of the sink, OCIO colour space to convert to first or None) of the output.

    The output's colour space is ``--output-colorspace``, else the plate's ``--colorspace``;
    without either, the plate's transfer (sRGB for a linear plate going to integer codes).
    """
    out = job.output_colorspace or job.colorspace
    if out is None:
        return (scene.source.transfer if scene.source.transfer != "linear" else "srgb"), None
    from ..io._colour import fast_transfer

    flag = "--output-colorspace" if job.output_colorspace else "--colorspace"
    fast = fast_transfer(out, flag)
    return (fast, None) if fast is not None else ("linear", out)


def export_paths(job: RenderJob) -> list[str]:
    return [p for p in (job.export_particles, job.export_splashes) if p]


def check_exports(job: RenderJob) -> None:
    """Refuse an export path of the wrong type before anything is rendered (issue 18)."""
    from ..impacts._export import check_export_path

    if job.export_particles:
        check_export_path(job.export_particles, "--export-particles")
    if job.export_splashes:
        check_export_path(job.export_splashes, "--export-splashes")


def refuse_partial_single_file_exports(job: RenderJob, scene: Scene, todo: list[int]) -> None:
    """A single export file holds the whole shot: refuse it for a chunk or a resumed job, which
    would write only some of the frames over the file of the whole shot."""
    from ..impacts._export import is_single_file

    missing = sorted(set(scene.frame_numbers) - set(todo))
    for flag, path in (
        ("--export-particles", job.export_particles),
        ("--export-splashes", job.export_splashes),
    ):
        if path and is_single_file(path) and missing:
            from ..io._patterns import frame_set_text

            raise SettingsError(
                f"{flag} {path}: one file holds the whole shot, but this run renders only some of its "
                f"frames (not {frame_set_text(missing)}: a farm chunk or a resumed job); "
                "use a per-frame pattern such as p.####.ply or p.####.csv"
            )


def open_exports(job: RenderJob, scene: Scene, sink) -> list:
    """(ExportSink, kind) of each export of the job; the video sink is aborted on a bad path."""
    from ..impacts import ExportSink

    exports = []
    try:
        for path, kind in ((job.export_particles, "particles"), (job.export_splashes, "splashes")):
            if path:
                # --particle-frame: by default world for a moving camera (its track's world frame)
                frame_space = job.particle_frame or ("world" if scene.camera_moves else "camera")
                export = ExportSink(
                    path, kind, frame_space=frame_space, up_cam=scene.up_cam, fps=scene.fps,
                    track_world_up=scene.camera_track.world_up if scene.camera_moves else None,
                )  # fmt: skip
                exports.append((export, kind))
    except BaseException:
        sink.abort()
        for export, _ in exports:
            export.abort()
        raise
    return exports


def write_exports(exports: list, frame, scene: Scene, settings_hash: str) -> None:
    """Write a rendered frame's particles / splash events (empty tables where there are none)."""
    from ..farm.manifest import FrameManifest
    from ..impacts import ParticleTable, SplashEventTable

    for export, kind in exports:
        if kind == "particles":
            table = frame.particles if frame.particles is not None else ParticleTable.empty(frame.number)
        else:
            table = frame.splash_events
            if table is None:
                table = SplashEventTable.empty(frame.number)
        export.write(table)
        path = export.frame_path(frame.number)
        if path is not None:
            FrameManifest(export.path).mark_done(frame.number, settings_hash, [path])
