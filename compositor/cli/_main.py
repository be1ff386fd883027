"""The main job: ``rainify INPUT --depth D --mask M [options] -o OUT`` (docs/design.md §10).

Its options are defined once, in :func:`main_options`, and reused by ``rainify job init``
so that a job file is exactly a saved command line.
"""

from __future__ import annotations

import click

from ..settings import RenderJob


def _vec3(ctx, param, value):
    if value is None:
        return None
    try:
        parts = [float(v) for v in value.split(",")]
    except ValueError:
        raise click.BadParameter(f"expected X,Y,Z, got {value!r}") from None
    if len(parts) != 3:
        raise click.BadParameter(f"expected three numbers X,Y,Z, got {value!r}")
    return tuple(parts)


def _pair(ctx, param, value):
    if value is None:
        return None
    try:
        parts = [float(v) for v in value.split(",")]
    except ValueError:
        raise click.BadParameter(f"expected NEAR,FAR, got {value!r}") from None
    if len(parts) != 2:
        raise click.BadParameter(f"expected two numbers NEAR,FAR, got {value!r}")
    return tuple(parts)


#: (decorator args, RenderJob field) for every option of the main command.
_OPTIONS = [
    (
        ("--depth", "-d"),
        dict(
            required=True,
            metavar="D",
            help="Depth map: EXR (Z/depth.Z/R/Y), 16-bit PNG or .npy; one file or a per-frame pattern.",
        ),
    ),
    (
        ("--mask", "-m"),
        dict(
            default=None,
            metavar="M",
            help="Material label mask PNG (integer labels or a colour palette); one image or a per-frame "
            "pattern (mask.####.png), which a moving --camera needs.",
        ),
    ),
    (
        ("--output", "-o"),
        dict(
            required=True,
            metavar="OUT",
            help="Output video (.mp4/.mov/...) or image sequence (shot.####.exr, %04d.png).",
        ),
    ),
    (("--materials",), dict(default=None, metavar="MAP", help="Material map TOML: mask label -> material.")),
    (
        ("--env",),
        dict(
            default=None,
            metavar="ENV",
            help="Lat-long environment map (EXR/.hdr); estimated from the frame when absent.",
        ),
    ),
    (
        ("--aov",),
        dict(
            default=None,
            metavar="PATTERN",
            help="Also write EXR passes: beauty RGBA, rain.RGBA, splash.RGBA, depth.Z, e.g. aov.####.exr.",
        ),
    ),
    (
        ("--aov-parts",),
        dict(
            type=click.Choice(["single", "multi"]),
            default="single",
            show_default=True,
            help="AOV EXR as one part with every layer, or one part per layer.",
        ),
    ),
    (
        ("--aov-precision",),
        dict(
            type=click.Choice(["half", "float"]),
            default="half",
            show_default=True,
            help="Pixel type of the AOV passes (depth.Z is always float).",
        ),
    ),
    (
        ("--rain",),
        dict(default=None, metavar="NAME", help="Rain preset: drizzle, moderate, heavy, downpour, storm."),
    ),
    (
        ("--rain-rate",),
        dict(
            type=float, default=None, metavar="MM_H", help="Rain rate in mm/h (default 10, or the preset's)."
        ),
    ),
    (
        ("--wind",),
        dict(
            default=None,
            callback=_vec3,
            metavar="X,Y,Z",
            help="Wind velocity in m/s, camera frame (x right, y down, z forward); "
            "with --camera, the track's world frame.",
        ),
    ),
    (
        ("--fov",),
        dict(type=float, default=60.0, show_default=True, help="Horizontal field of view in degrees."),
    ),
    (("--focal-px",), dict(type=float, default=None, help="Focal length in pixels (overrides --fov).")),
    (
        ("--up",),
        dict(
            default=None,
            callback=_vec3,
            metavar="X,Y,Z",
            help="World up in camera coordinates (default 0,-1,0).",
        ),
    ),
    (
        ("--pitch",),
        dict(
            type=float,
            default=None,
            metavar="DEG",
            help="Camera pitch in degrees, positive looking down (instead of --up).",
        ),
    ),
    (
        ("--camera",),
        dict(
            default=None,
            metavar="TRACK",
            help="Camera track: Nuke .chan, USD camera, JSON/CSV of 4x4 world-from-camera matrices.",
        ),
    ),
    (
        ("--units-per-metre",),
        dict(
            type=float,
            default=1.0,
            show_default=True,
            help="Scene units per metre of the camera track (100 for centimetres).",
        ),
    ),
    (
        ("--shutter",),
        dict(type=float, default=180.0, show_default=True, metavar="DEG", help="Shutter angle."),
    ),
    (
        ("--exposure",),
        dict(type=float, default=None, metavar="S", help="Exposure time in seconds (overrides --shutter)."),
    ),
    (
        ("--frames",),
        dict(default=None, metavar="SPEC", help="Frames to render: 1-48, 1001-1100x2, 1-10,20-30."),
    ),
    (
        ("--start-frame",),
        dict(type=int, default=1, show_default=True, help="Number of the input's first frame."),
    ),
    (("--seed",), dict(type=int, default=0, show_default=True, help="Random seed.")),
    (("--streaks/--no-streaks",), dict(default=True, help="Render rain streaks.")),
    (("--splashes/--no-splashes",), dict(default=True, help="Render splashes.")),
    (
        ("--splash-density",),
        dict(type=float, default=1.0, show_default=True, help="Scale the number of splashes."),
    ),
    (
        ("--splash-lod",),
        dict(
            type=click.Choice(["on", "off"]),
            default="on",
            show_default=True,
            callback=lambda ctx, param, value: value == "on",
            help="Level of detail of far splashes (thinned, weighted); off draws every droplet.",
        ),
    ),
    (("--depth-channel",), dict(default=None, help="EXR channel holding depth.")),
    (
        ("--depth-scale",),
        dict(
            type=float,
            default=None,
            help="Units per stored unit: metres (planar/radial, 16-bit PNG / .npy), pixels (disparity), "
            "1/m (inverse, with --depth-shift).",
        ),
    ),
    (
        ("--depth-kind",),
        dict(
            type=click.Choice(["planar", "radial", "inverse", "disparity"]),
            default="planar",
            show_default=True,
            help="Planar z, distance along the ray, relative inverse depth (MiDaS, Depth Anything) "
            "or stereo disparity in pixels.",
        ),
    ),
    (
        ("--depth-range",),
        dict(
            default=None,
            callback=_pair,
            metavar="NEAR,FAR",
            help="Inverse depth: the metres its largest and smallest values stand for.",
        ),
    ),
    (
        ("--depth-shift",),
        dict(
            type=float,
            default=None,
            metavar="PER_M",
            help="Inverse depth: 1/z = scale x value + shift, in 1/m (with --depth-scale).",
        ),
    ),
    (
        ("--baseline-m",),
        dict(type=float, default=None, metavar="M", help="Disparity: the stereo baseline in metres."),
    ),
    (
        ("--holes",),
        dict(
            type=click.Choice(["fill", "sky", "error"]),
            default="fill",
            show_default=True,
            help="Depth holes (NaN, inf, <= 0): filled from the surrounding surface (occlusion-aware), "
            "no surface (sky), or an error. The sky is a material named 'sky' in the material map.",
        ),
    ),
    (
        ("--resize-depth",),
        dict(is_flag=True, default=False, help="Allow a depth map of another resolution (resampled)."),
    ),
    (("--near",), dict(type=float, default=0.25, show_default=True, help="Nearest rain drop distance [m].")),
    (
        ("--far",),
        dict(
            type=float,
            default=40.0,
            show_default=True,
            help="Farthest individually drawn rain drop [m]; fog beyond.",
        ),
    ),
    (
        ("--max-drops",),
        dict(
            type=int,
            default=None,
            help="Streak budget per frame (far drops are thinned, energy-preserving); "
            "default 0.05 x the pixel count.",
        ),
    ),
    (
        ("--max-splashes",),
        dict(
            type=int,
            default=None,
            help="Splash budget per frame (far splashes are thinned, energy-preserving); "
            "default 50 per megapixel, at least 100.",
        ),
    ),
    (("--fog/--no-fog",), dict(default=True, help="Rain fog for the drops beyond --far.")),
    (
        ("--defocus/--no-defocus",),
        dict(
            default=False, help="Thin-lens defocus of the drops (--focus-m, --f-number, --sensor-width-mm)."
        ),
    ),
    (
        ("--focus-m",),
        dict(
            type=float, default=10.0, show_default=True, metavar="M", help="Focus distance for --defocus [m]."
        ),
    ),
    (("--f-number",), dict(type=float, default=2.8, show_default=True, help="Aperture for --defocus.")),
    (
        ("--sensor-width-mm",),
        dict(
            type=float,
            default=36.0,
            show_default=True,
            metavar="MM",
            help="Sensor width for --defocus (with the field of view it gives the focal length).",
        ),
    ),
    (("--codec",), dict(default="libx264", show_default=True, help="Video codec for video outputs.")),
    (
        ("--crf",),
        dict(type=int, default=18, show_default=True, help="Constant rate factor for video outputs."),
    ),
    (
        ("--transfer",),
        dict(
            type=click.Choice(["srgb", "rec709", "linear"]),
            default=None,
            help="Transfer function of the input (default: sRGB for 8-bit, linear for EXR).",
        ),
    ),
    (
        ("--colorspace",),
        dict(
            default=None,
            metavar="NAME",
            help="Colour space of the input in the OCIO config ($OCIO, else the built-in ACES studio "
            "config), e.g. ACEScg, 'ARRI LogC4', 'S-Log3 S-Gamut3'; srgb, rec709, linear are aliases.",
        ),
    ),
    (
        ("--output-colorspace",),
        dict(default=None, metavar="NAME", help="Colour space of the output (default: the input's)."),
    ),
    (
        ("--drips",),
        dict(
            default=None,
            metavar="TOML",
            help="Drips from heights (windowsills, trees): image point, fall height, rate.",
        ),
    ),
    (
        ("--surface-velocity",),
        dict(
            default=None,
            callback=_vec3,
            metavar="X,Y,Z",
            help="Velocity of every surface in m/s (camera frame).",
        ),
    ),
    (
        ("--export-particles",),
        dict(
            default=None,
            metavar="FILE",
            help="Write the drawn splash droplets: p.####.ply / p.####.csv per frame, or p.csv / p.usd.",
        ),
    ),
    (
        ("--export-splashes",),
        dict(default=None, metavar="FILE", help="Write one row per splash event: s.csv or s.####.csv."),
    ),
    (
        ("--particle-frame",),
        dict(
            type=click.Choice(["camera", "world"]),
            default=None,
            help="Axes of the exports: camera (x right, y down, z forward) or world (y up; with a moving "
            "--camera, the track's world frame). Default: camera, or world for a moving camera.",
        ),
    ),
    (("--progress/--no-progress",), dict(default=True, help="Progress bar on stderr.")),
]


def main_options(f):
    """Attach every option of the main command to a click command."""
    for decls, kwargs in reversed(_OPTIONS):
        f = click.option(*decls, **kwargs)(f)
    return f


def job_from_options(input_path: str, options: dict) -> RenderJob:
    """Build a RenderJob from the parsed click options."""
    opts = {k: v for k, v in options.items() if k != "preview"}
    return RenderJob(input=input_path, **opts)


@click.command("composite", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("input_path", metavar="INPUT")
@main_options
@click.option(
    "--preview", type=int, default=None, metavar="FRAME", help="Render only FRAME to the still image -o."
)
def composite_cmd(input_path, preview, **options):
    """Add rain streaks and splashes to INPUT (a video or image sequence)."""
    from ..pipeline import render_preview, run_job

    job = job_from_options(input_path, options)
    if preview is not None:
        render_preview(job, preview, job.output)
        click.echo(f"wrote {job.output}", err=True)
        return
    result = run_job(job)
    msg = f"wrote {len(result.frames_written)} frame(s) to {job.output}"
    if result.frames_skipped:
        msg += f" ({len(result.frames_skipped)} already done, skipped)"
    click.echo(msg, err=True)


COMMANDS = [composite_cmd]


@click.command("bench")
@click.option("--quick", is_flag=True, help="Fewer frames and no 2160p (a smoke run).")
@click.option(
    "--memory-frames",
    default="48,480",
    show_default=True,
    help="Frame counts whose peak RSS is measured, each in its own process ('' to skip).",
)
@click.option("--json", "json_path", default=None, help="Also write the figures as JSON to this file.")
def bench_cmd(quick, memory_frames, json_path):
    """Benchmark: the video I/O floor, end-to-end fps, scaling, memory, sampler throughput."""
    import json

    from ..bench import format_results, run_benchmark

    frames = tuple(int(v) for v in memory_frames.split(",") if v.strip())
    results = run_benchmark(quick=quick, memory_frames=frames)
    click.echo(format_results(results))
    if json_path:
        from .._atomic import atomic_write_text

        atomic_write_text(json_path, json.dumps(results, indent=2))


COMMANDS.append(bench_cmd)
