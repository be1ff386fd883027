"""Farm commands: ``rainify render``, ``rainify job init``, ``rainify assemble`` (docs/design.md §9, §10)."""

from __future__ import annotations

import click

_CTX = {"help_option_names": ["-h", "--help"]}


@click.command("render", context_settings=_CTX)
@click.argument("job_file", metavar="JOB.toml")
@click.option(
    "--frames",
    default=None,
    metavar="SPEC",
    help="Frames to render (overrides the job's): 1-100, 1001-1100x2, 1-10,20-30.",
)
@click.option(
    "--chunk",
    type=int,
    default=None,
    metavar="N",
    help="Frames per task for --workers > 1 or Ray (default: about 4 tasks per worker).",
)
@click.option(
    "--backend",
    type=click.Choice(["local", "ray"]),
    default="local",
    show_default=True,
    help="local: this machine; ray: a Ray cluster (pip install 'rainify[ray]').",
)
@click.option(
    "--address",
    default=None,
    metavar="ADDR",
    help="Ray cluster address (ray://host:10001, host:6379 or auto); default a local Ray instance.",
)
@click.option(
    "--workers",
    type=int,
    default=1,
    show_default=True,
    metavar="N",
    help="Worker processes (local), or CPUs of the local Ray instance.",
)
@click.option(
    "--retries",
    type=int,
    default=2,
    show_default=True,
    metavar="N",
    help="Times a failed chunk is tried again (--workers > 1 or Ray).",
)
@click.option("--progress/--no-progress", default=None, help="Progress bar on stderr (default: the job's).")
def render_cmd(job_file, frames, chunk, backend, address, workers, retries, progress):
    """Render the job saved in JOB.toml, all of it or --frames SPEC (for render farms).

    Frames already written for the same settings are skipped, so a killed or interrupted job
    resumes where it stopped when run again.
    """
    from ..farm.framespec import parse_frame_spec
    from ..farm.jobfile import load_job_file
    from ..farm.runner import render_frames

    job = load_job_file(job_file)
    frame_list = parse_frame_spec(frames) if frames is not None else None
    result = render_frames(
        job,
        frame_list,
        backend=backend,
        workers=workers,
        chunk_size=chunk,
        address=address,
        max_retries=retries,
        progress=progress,
    )
    msg = f"wrote {len(result.frames_written)} frame(s) to {job.output}"
    if result.frames_skipped:
        msg += f" ({len(result.frames_skipped)} already done, skipped)"
    click.echo(msg, err=True)


def _main_option_params() -> list[click.Parameter]:
    """The main command's options, with ``-o`` left free for the job file.

    ``rainify job init`` takes the main command's flags; the render output is given as
    ``--output OUT`` there, because ``-o`` names the job file (``-o job.toml``).
    """
    from ._main import main_options

    def _target():  # pragma: no cover - never called; only collects the options
        return None

    params = list(reversed(main_options(_target).__click_params__))
    for p in params:
        if p.name == "output":
            p.opts = [o for o in p.opts if o != "-o"]
            p.help = "Render output: video or image sequence (shot.####.exr)."
    return params


def _make_job_group() -> click.Group:
    @click.group("job", context_settings=_CTX)
    def job_group():
        """Job files for `rainify render` (render farms)."""

    def init_callback(input_path, job_path, **options):
        from ..farm.jobfile import write_job_file
        from ._main import job_from_options

        job = job_from_options(input_path, options)
        write_job_file(job, job_path)
        click.echo(f"wrote {job_path}", err=True)

    init_cmd = click.Command(
        "init",
        context_settings=_CTX,
        callback=init_callback,
        params=[
            click.Argument(["input_path"], metavar="INPUT"),
            *_main_option_params(),
            click.Option(
                ["-o", "--job-file", "job_path"],
                required=True,
                metavar="JOB.toml",
                help="The job file to write.",
            ),
        ],
        help="Write a job file from the main command's flags: `rainify job init INPUT --depth D "
        "[OPTIONS] --output OUT -o job.toml`.",
        short_help="Write a job file from the main command's flags.",
    )
    job_group.add_command(init_cmd)
    return job_group


job_group = _make_job_group()


@click.command("assemble", context_settings=_CTX)
@click.argument("sequence", metavar="SEQUENCE")
@click.option("-o", "--output", required=True, metavar="OUT", help="Video file to write (.mp4, .mov, ...).")
@click.option(
    "--audio",
    "audio_from",
    default=None,
    metavar="FROM",
    help="Take the audio (and, unless --fps is given, the frame rate) from this video.",
)
@click.option("--fps", type=float, default=None, help="Frame rate (default: --audio's, else the sequence's).")
@click.option("--codec", default="libx264", show_default=True, help="Video codec.")
@click.option("--crf", type=int, default=18, show_default=True, help="Constant rate factor.")
@click.option("--frames", default=None, metavar="SPEC", help="Only these frames of the sequence.")
@click.option("--progress/--no-progress", default=True, help="Progress bar on stderr.")
@click.option(
    "--start-frame",
    type=int,
    default=1,
    show_default=True,
    help="Number of the --audio video's first frame (as rendered); the audio is cut to the frames.",
)
def assemble_cmd(sequence, output, audio_from, fps, codec, crf, frames, progress, start_frame):
    """Turn a finished image SEQUENCE (shot.####.exr) into a video, keeping fps and audio."""
    from ..farm.assemble import assemble_sequence

    n = assemble_sequence(
        sequence,
        output,
        audio_from=audio_from,
        fps=fps,
        codec=codec,
        crf=crf,
        frames=frames,
        progress=progress,
        start_frame=start_frame,
    )
    click.echo(f"wrote {n} frame(s) to {output}", err=True)


COMMANDS = [render_cmd, job_group, assemble_cmd]
