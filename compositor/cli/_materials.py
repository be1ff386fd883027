"""``rainify materials ...`` and ``rainify splash ...``: the EGSR07 splash model on the command line.

Outputs are written atomically (temp file + rename) and never over an input file.
"""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from ..errors import InputError, SettingsError


def _load(name_or_path: str):
    from ..splash import load_material

    return load_material(name_or_path)


def _input_files(arg: str) -> list[Path]:
    """The file(s) a NAME|PATH argument reads: the path itself, or the shipped preset."""
    from .._resources import presets_dir
    from ..splash.model import canonical_name

    p = Path(arg)
    if p.is_file():
        return [p]
    preset = presets_dir("materials") / f"{canonical_name(arg)}.toml"
    return [preset] if preset.is_file() else []


def _guard_output(out: Path, inputs: list[str]) -> None:
    """Refuse to write over an input file (a given path or a shipped preset it names)."""
    if not out.exists():
        return
    for src in inputs:
        for p in _input_files(src):
            if p.resolve() == out.resolve():
                raise InputError(out, "output would overwrite an input file; choose another -o")


def _write(out: str | None, text: str, inputs: list[str] = ()) -> None:
    from .._atomic import atomic_write_text

    if out is None or out == "-":
        click.echo(text, nl=not text.endswith("\n"))
        return
    path = Path(out)
    _guard_output(path, list(inputs))
    atomic_write_text(path, text)
    click.echo(f"wrote {path}", err=True)


# ---------------------------------------------------------------------- materials
@click.group("materials")
def materials_group() -> None:
    """List, show, blend and edit EGSR07 splash materials."""


@materials_group.command("list")
@click.option("--format", "fmt", type=click.Choice(["table", "json"]), default="table")
def materials_list(fmt: str) -> None:
    """The shipped presets: name, category, provenance."""
    from ..splash import list_materials

    mats = list_materials()
    if fmt == "json":
        rows = [{"name": m.name, "category": m.category, "provenance": m.provenance} for m in mats]
        click.echo(json.dumps(rows, indent=2))
        return
    width = max((len(m.name) for m in mats), default=4)
    click.echo(f"{'name':<{width}}  {'category':<9}  provenance")
    for m in mats:
        click.echo(f"{m.name:<{width}}  {m.category:<9}  {m.provenance}")


@materials_group.command("show")
@click.argument("material")
@click.option("--format", "fmt", type=click.Choice(["toml", "json"]), default="toml")
def materials_show(material: str, fmt: str) -> None:
    """The coefficient vectors of MATERIAL (a preset name or a TOML path)."""
    m = _load(material)
    if fmt == "json":
        d = m.to_dict()
        d["head_on"] = m.head_on()
        click.echo(json.dumps(d, indent=2))
    else:
        click.echo(m.to_toml(), nl=False)


@materials_group.command("blend")
@click.argument("material_a")
@click.argument("material_b")
@click.option("--beta", type=float, required=True, help="M = (1-beta) A + beta B (EGSR07 eq. 2).")
@click.option("--name", default=None, help="Name of the new material.")
@click.option("-o", "--output", required=True, help="Output TOML file ('-' for stdout).")
def materials_blend(material_a, material_b, beta, name, output) -> None:
    """A novel material (1 - beta) A + beta B (EGSR07 eq. 2)."""
    from ..splash import blend

    if not (0.0 <= beta <= 1.0):
        raise SettingsError(f"--beta must lie in [0, 1], got {beta}")
    a, b = _load(material_a), _load(material_b)
    if name is None and output not in (None, "-"):
        name = Path(output).stem
    m = blend([a, b], [1.0 - beta, beta], name=name)
    if m is a or m is b:  # beta 0 or 1 with the input's own name: still write a copy
        m = m.renamed(name or m.name)
    _write(output, m.to_toml(), [material_a, material_b])


def _parse_bias(values: tuple[str, ...]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in values:
        key, sep, val = item.partition("=")
        if not sep:
            raise SettingsError(f"--bias expects KEY=VALUE (e.g. mu_theta=10), got {item!r}")
        try:
            out[key.strip()] = out.get(key.strip(), 0.0) + float(val)
        except ValueError:
            raise SettingsError(f"--bias {item!r}: {val!r} is not a number") from None
    return out


@materials_group.command("edit")
@click.argument("material")
@click.option("--bias", multiple=True, help="Global bias KEY=VALUE in paper units (repeatable).")
@click.option("--azimuthal-scale", "S", type=float, default=None, help="EGSR07 eq. 3 scale S.")
@click.option("--name", default=None, help="Name of the new material.")
@click.option("-o", "--output", required=True, help="Output TOML file ('-' for stdout).")
def materials_edit(material, bias, S, name, output) -> None:
    """Global biases and/or the azimuthal bias S (EGSR07 §6.3) applied to MATERIAL."""
    from ..splash import add_bias, azimuthal_scale

    m = _load(material)
    if name is None:
        name = Path(output).stem if output not in (None, "-") else f"{m.name}_edited"
    biases = _parse_bias(bias)
    if biases:
        m = add_bias(m, biases, name=name)
    if S is not None:
        m = azimuthal_scale(m, S, name=name)
    if m.name != name:
        m = m.renamed(name)
    _write(output, m.to_toml(), [material])


# ---------------------------------------------------------------------- splash
@click.group("splash")
def splash_group() -> None:
    """Sample and plot EGSR07 splashes."""


SAMPLE_COLUMNS = (
    "event",
    "droplet",
    "phi_deg",
    "theta_deg",
    "speed_m_s",
    "vx_local",
    "vy_local",
    "vz_local",
    "radius_m",
)


def sample_rows(sample) -> dict[str, np.ndarray]:
    """Column arrays of a :class:`~compositor.splash.SplashSample` for CSV/JSON output."""
    v = sample.velocity_local_m_s
    return {
        "event": sample.event,
        "droplet": sample.droplet,
        "phi_deg": sample.phi_deg,
        "theta_deg": sample.theta_deg,
        "speed_m_s": sample.speed_m_s,
        "vx_local": v[:, 0],
        "vy_local": v[:, 1],
        "vz_local": v[:, 2],
        "radius_m": sample.radius_m,
    }


@splash_group.command("sample")
@click.option("--material", required=True, help="Preset name or material TOML path.")
@click.option("--alpha", "alpha_deg", type=float, required=True, help="Inclination [deg].")
@click.option("--events", type=click.IntRange(min=1), default=1, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--impact-speed",
    "impact_speed",
    type=float,
    default=None,
    help="Impact speed [m/s] (default: the reference 6.32 m/s).",
)
@click.option("--drop-radius-mm", type=float, default=None, help="Impacting drop radius [mm] (default 1).")
@click.option("--format", "fmt", type=click.Choice(["csv", "json"]), default="csv")
@click.option("-o", "--output", default=None, help="Output file (default stdout).")
def splash_sample(material, alpha_deg, events, seed, impact_speed, drop_radius_mm, fmt, output):
    """Sampled droplets, one row per droplet (velocity in the local frame x, y, -d)."""
    from .._constants import REFERENCE_DROP_RADIUS_M, REFERENCE_IMPACT_SPEED_M_S
    from ..splash import sample_splashes

    m = _load(material)
    if not (0.0 <= alpha_deg <= 180.0):
        raise SettingsError(f"--alpha must lie in [0, 180] deg, got {alpha_deg}")
    speed = REFERENCE_IMPACT_SPEED_M_S if impact_speed is None else impact_speed
    if speed < 0:
        raise SettingsError(f"--impact-speed must be >= 0, got {speed}")
    a0 = REFERENCE_DROP_RADIUS_M if drop_radius_mm is None else drop_radius_mm * 1e-3
    if a0 <= 0:
        raise SettingsError(f"--drop-radius-mm must be > 0, got {drop_radius_mm}")
    rng = np.random.default_rng(seed)
    s = sample_splashes(m, alpha_deg, rng, n_events=events, impact_speed_m_s=speed, drop_radius_m=a0)
    cols = sample_rows(s)
    if fmt == "csv":
        # One %-format per row over Python lists: ~10x faster than csv.writer on arrays.
        row_fmt = ",".join("%d" if c in ("event", "droplet") else "%.9g" for c in SAMPLE_COLUMNS)
        rows = zip(*(cols[c].tolist() for c in SAMPLE_COLUMNS), strict=True)
        body = "\n".join(row_fmt % row for row in rows)
        text = ",".join(SAMPLE_COLUMNS) + "\n" + body + ("\n" if body else "")
    else:
        text = json.dumps(
            {
                "material": m.name,
                "alpha_deg": alpha_deg,
                "n_events": s.n_events,
                "n_dropped": s.n_dropped,
                "impact_speed_m_s": speed,
                "drop_radius_m": a0,
                "seed": seed,
                "droplets": [
                    dict(zip(SAMPLE_COLUMNS, row, strict=True))
                    for row in zip(*(cols[c].tolist() for c in SAMPLE_COLUMNS), strict=True)
                ],
            }
        )
    _write(output, text, [material])


@splash_group.command("plot")
@click.option("--material", required=True, help="Preset name or material TOML path.")
@click.option("--alpha", "alpha_deg", type=float, default=30.0, show_default=True)
@click.option("--events", type=click.IntRange(min=1), default=200, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("-o", "--output", required=True, help="Output image (.png, .pdf, .svg).")
def splash_plot(material, alpha_deg, events, seed, output):
    """EGSR07-style figure: P_N, P_v, P_theta with model curves, surfaces, 3D trajectories."""
    from ..splash.plots import material_figure, save_figure

    m = _load(material)
    fig = material_figure(m, alpha_deg, np.random.default_rng(seed), n_events=events)
    _guard_output(Path(output), [material])
    save_figure(fig, output)
    click.echo(f"wrote {output}", err=True)


@splash_group.command("contact-sheet")
@click.option("--alpha", "alpha_deg", type=float, default=0.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("-o", "--output", required=True, help="Output image (.png, .pdf, .svg).")
def splash_contact_sheet(alpha_deg, seed, output):
    """One page comparing every preset: a 3D splash, counts, speeds and elevations."""
    from ..splash import list_materials
    from ..splash.plots import contact_sheet, save_figure

    fig = contact_sheet(list_materials(), alpha_deg, np.random.default_rng(seed))
    save_figure(fig, output)
    click.echo(f"wrote {output}", err=True)


COMMANDS = [materials_group, splash_group]
