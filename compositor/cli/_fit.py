"""``rainify measure``, ``rainify fit`` and ``rainify rig``: measuring and fitting splashes.

EGSR07 §4–5 on the command line (docs/design.md §6):

* ``rainify measure VIDEO --rig rig.toml --alpha DEG -o rows.csv`` — droplets of a
  light-sheet video (:mod:`compositor.splash.measure`);
* ``rainify fit ROWS.csv [ROWS.csv ...] -o NAME.toml [--report fit.png]`` — the 54
  coefficients (:mod:`compositor.splash.fit`);
* ``rainify rig simulate --material NAME --alpha DEG --events N -o lightsheet.mp4`` — a
  virtual light-sheet video, and ``rainify rig sample-rows`` — ideal measurement rows
  straight from the model (:mod:`compositor.splash.rig`).

User errors are :class:`~compositor.errors.RainifyError` (one line, exit 2); outputs are
written atomically and never over an input; a failed command leaves no output behind.
"""

from __future__ import annotations

import os
from pathlib import Path

import click

from ..errors import InputError, SettingsError


def _guard_output(out: Path, inputs) -> None:
    for src in inputs:
        p = Path(src)
        if p.exists() and out.exists() and p.resolve() == out.resolve():
            raise InputError(out, "output would overwrite an input file; choose another -o")


def _check_folder(out: Path) -> None:
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(out, f"output folder {folder} does not exist")


def _parse_alphas(text: str) -> list[float]:
    """Inclinations from ``0,10,20`` or an arithmetic progression ``0,10,...,50``."""
    tokens = [t.strip() for t in text.split(",") if t.strip()]
    values: list[float] = []
    progression = "..." in tokens
    if progression and not (len(tokens) == 4 and tokens[2] == "..."):
        raise SettingsError("--alphas: write a progression as FIRST,SECOND,...,LAST (e.g. 0,10,...,50)")
    for part in tokens:
        if part == "...":
            continue
        try:
            values.append(float(part))
        except ValueError:
            raise SettingsError(f"--alphas: {part!r} is not a number (give e.g. 0,10,20,30,40,50)") from None
    if progression:
        first, second, last = values
        step = second - first
        if not step > 0 or last < second:
            raise SettingsError("--alphas: FIRST,SECOND,...,LAST needs FIRST < SECOND <= LAST")
        count = int(round((last - first) / step))
        if abs(first + count * step - last) > 1e-9 * max(1.0, abs(last)):
            raise SettingsError(f"--alphas: {last:g} is not reached in steps of {step:g} from {first:g}")
        values = [first + k * step for k in range(count + 1)]
    if not values:
        raise SettingsError("--alphas: give at least one inclination, e.g. 0,10,20,30,40,50")
    for a in values:
        if not 0.0 <= a <= 90.0:
            raise SettingsError(f"--alphas: inclination {a:g} is outside 0-90 degrees")
    return values


def _check_alpha(alpha: float) -> None:
    if not 0.0 <= alpha <= 90.0:
        raise SettingsError(f"--alpha must be within 0-90 degrees, got {alpha:g}")


# ---------------------------------------------------------------------- measure
@click.command("measure")
@click.argument("video", type=click.Path(dir_okay=False))
@click.option(
    "--rig",
    "rig_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Rig TOML: focal_px, sheet_distance_m, sheet_depth_m, fps, width, height, sheet_side.",
)
@click.option("--alpha", "alpha_deg", required=True, type=float, help="Sample inclination [deg], 0-90.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Rows CSV to write.")
def measure_cmd(video: str, rig_path: str, alpha_deg: float, output: str) -> None:
    """Measure splash droplets in a light-sheet VIDEO (or image sequence, shot.####.png).

    Writes one row per droplet: event, alpha_deg, phi_deg, theta_deg, speed_m_s, plus
    rho_px, frame, impact_frame, u_px, v_px and flags (split / merged / merged_unresolved).
    """
    from ..splash.fit import write_rows_csv
    from ..splash.measure import measure_video
    from ..splash.rig import load_rig

    _check_alpha(alpha_deg)
    out = Path(output)
    _check_folder(out)
    _guard_output(out, [video, rig_path])
    rig = load_rig(rig_path)
    meas = measure_video(video, rig, alpha_deg)
    write_rows_csv(out, meas.rows, meas.extra)
    for line in meas.summary_lines():
        click.echo(line, err=True)
    click.echo(f"wrote {out}", err=True)


# ---------------------------------------------------------------------- fit
@click.command("fit")
@click.argument("rows_csv", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Material TOML.")
@click.option("--name", default=None, help="Material name (default: the output file's stem).")
@click.option(
    "--category",
    default="misc",
    show_default=True,
    type=click.Choice(["rough", "smooth", "non-rigid", "misc"]),
    help="EGSR07 Fig. 6 class.",
)
@click.option(
    "--report",
    "report",
    default=None,
    type=click.Path(dir_okay=False),
    help="Write the report figure (sector values over the fitted surfaces), e.g. fit.png.",
)
@click.option(
    "--crown-height-mm",
    default=0.0,
    show_default=True,
    type=float,
    help="Crown height at the reference impact (side-view measurement, EGSR07 §4.2).",
)
@click.option("--crown-radius-mm", default=0.0, show_default=True, type=float, help="Crown radius.")
@click.option("--corona/--no-corona", default=False, show_default=True, help="Crown formed?")
def fit_cmd(rows_csv, output, name, category, report, crown_height_mm, crown_radius_mm, corona) -> None:
    """Fit the 54 EGSR07 coefficients to measurement ROWS_CSV files (EGSR07 §5.2).

    Rows: event, alpha_deg, phi_deg (0-180), theta_deg, speed_m_s; events from different
    files are kept apart. Prints each surface's RMS error and the sectors left out.
    """
    from ..splash.fit import concat_rows, fit_material, plot_fit_report, read_rows_csv

    out = Path(output)
    _check_folder(out)
    _guard_output(out, rows_csv)
    if report is not None:
        rep = Path(report)
        _check_folder(rep)
        _guard_output(rep, rows_csv)
        if rep.resolve() == out.resolve():
            raise SettingsError("--report and -o must be different files")
    rows = concat_rows([read_rows_csv(p) for p in rows_csv])
    result = fit_material(
        rows,
        name or out.stem,
        category,
        crown_height_mm=crown_height_mm,
        crown_radius_mm=crown_radius_mm,
        forms_corona=corona,
    )
    try:
        result.material.validate(out)
    except InputError as exc:
        raise InputError(
            out, f"the fitted surfaces are not usable ({exc.problem}); measure more events or inclinations"
        ) from None
    if report is not None:
        plot_fit_report(result, report)
    try:
        from .._atomic import atomic_write_text

        atomic_write_text(out, result.material.to_toml())
    except BaseException:
        if report is not None and os.path.exists(report):
            os.unlink(report)
        raise
    for line in result.summary_lines():
        click.echo(line, err=True)
    click.echo(f"wrote {out}" + (f" and {report}" if report else ""), err=True)


# ---------------------------------------------------------------------- rig
@click.group("rig")
def rig_group() -> None:
    """The virtual light-sheet rig: simulated videos and ideal measurement rows."""


@rig_group.command("simulate")
@click.option("--material", required=True, help="Preset name or material TOML.")
@click.option("--alpha", "alpha_deg", required=True, type=float, help="Sample inclination [deg], 0-90.")
@click.option("--events", "n_events", default=1, show_default=True, type=int, help="Splashes to film.")
@click.option("--seed", default=0, show_default=True, type=int, help="Random seed.")
@click.option(
    "--rig",
    "rig_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="Rig TOML (default: 640x480, 60 fps, f=400 px, z_l=1 m, h=2 cm; written beside -o).",
)
@click.option(
    "-o",
    "--output",
    required=True,
    help="lightsheet.mp4 (.mov/.mkv; lossless H.264) or an image sequence lightsheet.####.png.",
)
def rig_simulate_cmd(material, alpha_deg, n_events, seed, rig_path, output) -> None:
    """Film splashes with the virtual light-sheet rig (EGSR07 Fig. 3-4).

    Without --rig, the rig used is written beside the video as STEM.rig.toml, ready for
    `rainify measure VIDEO --rig STEM.rig.toml`.
    """
    import numpy as np

    from ..io import is_pattern
    from ..splash import load_material
    from ..splash.rig import LightSheetRig, load_rig, simulate_lightsheet, write_frames

    _check_alpha(alpha_deg)
    if n_events < 1:
        raise SettingsError(f"--events must be at least 1, got {n_events}")
    out = Path(output)
    _check_folder(out)
    inputs = [material] + ([rig_path] if rig_path else [])
    _guard_output(out, inputs)
    mat = load_material(material)
    rig = load_rig(rig_path) if rig_path else LightSheetRig()
    video = simulate_lightsheet(mat, alpha_deg, n_events, np.random.default_rng(seed), rig)
    rig_out = None
    if rig_path is None:
        stem = out.name.split(".")[0] if is_pattern(out) else out.stem
        rig_out = out.with_name(f"{stem}.rig.toml")
        _guard_output(rig_out, inputs)
    written = write_frames(video.frames, out, rig.fps)
    if rig_out is not None:
        try:
            video.rig.save(rig_out)
        except BaseException:
            for p in written:
                p.unlink(missing_ok=True)
            raise
    click.echo(
        f"{n_events} splash(es), {video.frames.shape[0]} frames; {video.truth['event'].size} droplets "
        f"visible of {video.n_sampled} ({video.n_unlit} on the unlit side, {video.n_outside} outside "
        f"the frame, {video.n_unexposed} while the shutter was closed); impacts at frames "
        f"{video.impact_frame.tolist()}",
        err=True,
    )
    click.echo(f"wrote {out}" + (f" and {rig_out}" if rig_out else ""), err=True)


@rig_group.command("sample-rows")
@click.option("--material", required=True, help="Preset name or material TOML.")
@click.option(
    "--alphas",
    default="0,10,20,30,40,50",
    show_default=True,
    help="Inclinations [deg]: 0,10,20 or 0,10,...,50.",
)
@click.option(
    "--events",
    "n_events",
    default=10,
    show_default=True,
    type=int,
    help="Splashes per inclination (EGSR07 measured 10).",
)
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Rows CSV to write.")
def rig_sample_rows_cmd(material, alphas, n_events, seed, output) -> None:
    """Ideal measurement rows straight from the model (measured half, phi in 0-180)."""
    import numpy as np

    from ..splash import load_material
    from ..splash.fit import write_rows_csv
    from ..splash.rig import sample_rows

    alpha_list = _parse_alphas(alphas)
    if n_events < 1:
        raise SettingsError(f"--events must be at least 1, got {n_events}")
    out = Path(output)
    _check_folder(out)
    _guard_output(out, [material])
    rows = sample_rows(load_material(material), alpha_list, n_events, np.random.default_rng(seed))
    write_rows_csv(out, rows)
    click.echo(f"{rows.n_droplets} droplets of {rows.n_events} events; wrote {out}", err=True)


COMMANDS = [measure_cmd, fit_cmd, rig_group]
