"""What a job's settings mean for the rain: presets, rate and wind, exposure, up, budgets."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._resources import presets_dir
from .._tomlfile import read_toml
from ..errors import InputError, SettingsError
from ..scene.camera import Intrinsics, normalise_up, up_from_pitch
from ..settings import RenderJob

#: Rain rate used when neither --rain nor --rain-rate is given [mm/h] ("moderate").
DEFAULT_RAIN_RATE_MM_H = 10.0


@dataclass(frozen=True)
class RainPreset:
    """A named rain (presets/rain/*.toml)."""

    name: str
    description: str
    rain_rate_mm_h: float
    wind_m_s: tuple[float, float, float]


def list_rain_presets() -> list[RainPreset]:
    """Every shipped rain preset, sorted by rate."""
    out = [load_rain_preset(p.stem) for p in sorted(presets_dir("rain").glob("*.toml"))]
    return sorted(out, key=lambda p: p.rain_rate_mm_h)


def load_rain_preset(name: str) -> RainPreset:
    """A rain preset by name (``drizzle``, ``moderate``, ``heavy``, ``downpour``, ``storm``) or path."""
    path = Path(name) if name.endswith(".toml") else presets_dir("rain") / f"{name}.toml"
    if not path.is_file():
        import difflib

        names = [p.stem for p in presets_dir("rain").glob("*.toml")]
        near = difflib.get_close_matches(name, names, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else f"; known: {', '.join(sorted(names))}"
        raise SettingsError(f"--rain: unknown rain preset '{name}'{hint}")
    data = read_toml(path, "rain preset")
    try:
        wind = tuple(float(v) for v in data.get("wind_m_s", (0.0, 0.0, 0.0)))
        return RainPreset(
            data.get("name", path.stem), data.get("description", ""), float(data["rain_rate_mm_h"]), wind
        )  # type: ignore[arg-type]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"is not a valid rain preset ({exc})") from None


#: Streaks drawn per pixel of the frame when --max-drops is not given. On software GL the
#: streak pass costs about linearly in the instance count; the drop field's thinning keeps
#: the expected coverage whatever the budget, so the budget only trades noise in the far,
#: faint rain for speed. 0.05/px gives ~100k streaks at 1080p.
STREAKS_PER_PIXEL = 0.05


#: Projected droplet radius [px] from which every splash is drawn (compositor.impacts LOD:
#: smaller splashes are kept with probability (r/r_min)^2 and weight 1/p, energy-preserving).
#: Rain splash droplets (median radius 0.1 mm) are ~0.03 px at 5 m in 1080p; at 0.2 px about
#: 0.05 droplets per pixel are drawn at 25 mm/h on the sample street, whatever the resolution.
SPLASH_LOD_MIN_RADIUS_PX = 0.2


#: Splashes drawn per frame and megapixel when --max-splashes is not given, and the least
#: budget. The level of detail keeps ~90 splashes per megapixel and frame on the sample street
#: at 25 mm/h with SPLASH_LOD_MIN_RADIUS_PX (their drawing is most of a frame's cost on
#: software GL); with the budget, heavier rain thins its far splashes more instead of costing
#: in proportion to the rain rate (energy-preserving either way, see compositor.impacts).
SPLASHES_PER_MEGAPIXEL = 50
MIN_SPLASH_BUDGET = 100


def splash_budget(intrinsics: Intrinsics) -> int:
    """Default splash budget per frame for an image of this size."""
    return max(MIN_SPLASH_BUDGET, int(SPLASHES_PER_MEGAPIXEL * intrinsics.width * intrinsics.height / 1e6))


def streak_budget(intrinsics: Intrinsics) -> int:
    """Default number of streaks per frame for an image of this size."""
    return max(5_000, int(STREAKS_PER_PIXEL * intrinsics.width * intrinsics.height))


def exposure_seconds(job: RenderJob, fps: float) -> float:
    """Exposure time: ``--exposure`` or shutter angle / 360 / fps (docs/design.md §7)."""
    if job.exposure is not None:
        return float(job.exposure)
    return float(job.shutter) / 360.0 / float(fps)


def rain_parameters(job: RenderJob) -> tuple[float, np.ndarray]:
    """(rain rate [mm/h], wind [m/s]) from the preset and explicit flags (flags win)."""
    preset = load_rain_preset(job.rain) if job.rain else None
    rate = (
        job.rain_rate
        if job.rain_rate is not None
        else (preset.rain_rate_mm_h if preset else DEFAULT_RAIN_RATE_MM_H)
    )
    wind = job.wind if job.wind is not None else (preset.wind_m_s if preset else (0.0, 0.0, 0.0))
    return float(rate), np.asarray(wind, np.float64)


def up_vector(job: RenderJob) -> np.ndarray:
    """World up in camera coordinates from ``--up`` or ``--pitch`` (default level camera)."""
    if job.up is not None:
        return normalise_up(job.up)
    if job.pitch is not None:
        return up_from_pitch(job.pitch)
    return np.array([0.0, -1.0, 0.0])
