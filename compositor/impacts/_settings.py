"""Settings of the splash stage and the user's drip sources (``--drips drips.toml``)."""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass

from ..errors import InputError, SettingsError

#: Default largest age of a splash droplet [s]. A 1.7 m/s droplet launched at 60° is back on a
#: level surface after 2 v sin(theta) / g ~ 0.3 s; 0.5 s leaves room for the fastest droplets
#: falling onto lower ground while bounding how many earlier frames are regenerated.
DEFAULT_MAX_DROPLET_AGE_S: float = 0.5

#: Default level-of-detail threshold [px]: splashes whose typical droplet projects to a radius
#: below this are thinned (see :mod:`compositor.impacts._lod`). A 0.05 px droplet covers < 1 % of
#: a pixel, so only its energy is visible; splash droplets (~0.1 mm) reach it within ~1 m of a
#: 1080p camera, so nearly every splash of a street scene is thinned.
DEFAULT_LOD_MIN_RADIUS_PX: float = 0.05


@dataclass(frozen=True)
class SplashSettings:
    """Controls of the splash stage (the seed is the caller's, passed to the simulator).

    Attributes
    ----------
    density_scale : float
        Multiplier on the number of droplets per splash (``--splash-density``), >= 0.
    max_droplet_age_s : float
        A droplet older than this is dropped [s].
    drag : bool
        Quadratic air drag on splash droplets (sphere drag coefficient); off: pure ballistics.
    wind_drift : bool
        With ``drag``, the drag acts relative to the wind (droplets drift downwind).
    subframes : int
        Sub-frame times per exposure at which droplets and crowns are sampled (EGSR07 §6.2).
    crowns : bool
        Crowns on corona-forming materials at low inclination.
    crown_max_inclination_deg : float
        Largest inclination that still forms a crown [deg] ("low inclinations", EGSR07 §3.1).
    lod : bool
        Thin splashes whose droplets project far below a pixel (energy preserving).
    lod_min_radius_px : float
        Projected droplet radius below which the level-of-detail rule starts thinning [px].
    max_splashes_per_frame : int or None
        Budget of drawn splashes per frame (``--max-splashes``): when the level of detail at
        ``lod_min_radius_px`` would keep more splashes than this on average, the scene's
        threshold is raised (and, if needed, ``lod_min_keep_fraction`` lowered) until it keeps
        this many (``compositor.impacts._births.budgeted_lod``).
        The rule stays energy-preserving; heavier rain then costs about what the budget costs,
        and its far splashes are sparser and brighter. None: no budget.
    lod_min_keep_fraction : float
        Lowest keep probability of the thinning (bounds the weight 1/p of a kept splash). The
        default 0.01 keeps the sample street at 10 mm/h near 170k drawn droplets per frame
        (900k with 0.1); a kept far droplet then carries <~ 0.05 px^2 of energy, still far
        below a pixel, so the thinning does not show as speckle.
    """

    density_scale: float = 1.0
    max_droplet_age_s: float = DEFAULT_MAX_DROPLET_AGE_S
    drag: bool = False
    wind_drift: bool = False
    subframes: int = 8
    crowns: bool = True
    crown_max_inclination_deg: float = 10.0
    lod: bool = True
    lod_min_radius_px: float = DEFAULT_LOD_MIN_RADIUS_PX
    lod_min_keep_fraction: float = 0.01
    max_splashes_per_frame: int | None = None

    def __post_init__(self):
        def positive(name, value, *, allow_zero=False):
            ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or value < 0 or (value == 0 and not allow_zero):
                cmp = ">= 0" if allow_zero else "> 0"
                raise SettingsError(f"splash setting {name} must be a finite number {cmp}, got {value!r}")

        positive("density_scale", self.density_scale, allow_zero=True)
        positive("max_droplet_age_s", self.max_droplet_age_s)
        positive("lod_min_radius_px", self.lod_min_radius_px)
        positive("crown_max_inclination_deg", self.crown_max_inclination_deg, allow_zero=True)
        if not isinstance(self.subframes, int) or isinstance(self.subframes, bool) or self.subframes < 1:
            raise SettingsError(f"splash setting subframes must be an integer >= 1, got {self.subframes!r}")
        budget = self.max_splashes_per_frame
        if budget is not None and (not isinstance(budget, int) or isinstance(budget, bool) or budget < 1):
            raise SettingsError(f"--max-splashes must be a positive integer, got {budget!r}")
        if not (0.0 < self.lod_min_keep_fraction <= 1.0):
            raise SettingsError(
                f"splash setting lod_min_keep_fraction must be in (0, 1], got {self.lod_min_keep_fraction!r}"
            )


@dataclass(frozen=True)
class Drip:
    """A point that drips from a height: windowsills, trees, rooftops (EGSR07 abstract).

    Attributes
    ----------
    pixel_xy : (float, float)
        Image point (continuous pixel coordinates, x right, y down) where the drops land.
    fall_height_m : float
        Height the drops fall from, above the landing point [m].
    rate_hz : float
        Drops per second (regular dripping).
    drop_diameter_mm : float
        Diameter of the dripping drops [mm].
    material : str or None
        Material name of the landing surface; None = the material of the landing pixel.
    """

    pixel_xy: tuple[float, float]
    fall_height_m: float
    rate_hz: float
    drop_diameter_mm: float = 4.0
    material: str | None = None


_DRIP_FIELDS = {"pixel", "x", "y", "fall_height_m", "height_m", "rate_hz", "drop_diameter_mm", "material"}


def _number(path, where, table, key, lo, hi, *, default=None):
    if key not in table:
        if default is not None:
            return float(default)
        raise InputError(path, f"{where}: missing field '{key}'")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(path, f"{where}.{key} must be a number, got {value!r}")
    if not (lo < value <= hi):
        raise InputError(path, f"{where}.{key} must be in ({lo}, {hi}], got {value}")
    return float(value)


def load_drips(path: str | os.PathLike) -> list[Drip]:
    """Read drip sources from a TOML file.

    The file holds an array of tables ``[[drip]]``, each with ``pixel = [x, y]`` (or ``x`` and
    ``y``), ``fall_height_m``, ``rate_hz``, optionally ``drop_diameter_mm`` (default 4 mm, a
    typical drip from an edge) and ``material`` (a material name)::

        [[drip]]
        pixel = [812, 344]
        fall_height_m = 2.5
        rate_hz = 3.0

    Raises
    ------
    InputError
        Naming the file and the field when the file is missing, not TOML, or a field is wrong.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(path, "drips file not found") from None
    except OSError as exc:
        raise InputError(path, f"cannot read drips file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"not valid TOML ({exc})") from None
    unknown_top = set(data) - {"drip"}
    if unknown_top:
        raise InputError(path, f"unknown top-level key '{sorted(unknown_top)[0]}' (expected [[drip]] tables)")
    tables = data.get("drip", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise InputError(path, "'drip' must be an array of tables: [[drip]]")
    drips = []
    for i, table in enumerate(tables):
        where = f"drip[{i}]"
        unknown = set(table) - _DRIP_FIELDS
        if unknown:
            raise InputError(path, f"{where}: unknown field '{sorted(unknown)[0]}'")
        if "pixel" in table:
            pixel = table["pixel"]
            if (
                not isinstance(pixel, list)
                or len(pixel) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pixel)
                or not all(math.isfinite(v) for v in pixel)
            ):
                raise InputError(path, f"{where}.pixel must be [x, y] in pixels, got {pixel!r}")
            xy = (float(pixel[0]), float(pixel[1]))
        else:
            xy = (
                _number(path, where, table, "x", -math.inf, math.inf),
                _number(path, where, table, "y", -math.inf, math.inf),
            )
        if "fall_height_m" in table or "height_m" not in table:
            height = _number(path, where, table, "fall_height_m", 0.0, 1000.0)
        else:
            height = _number(path, where, table, "height_m", 0.0, 1000.0)
        rate = _number(path, where, table, "rate_hz", 0.0, 1000.0)
        diameter = _number(path, where, table, "drop_diameter_mm", 0.0, 10.0, default=4.0)
        material = table.get("material")
        if material is not None and (not isinstance(material, str) or not material.strip()):
            raise InputError(path, f"{where}.material must be a material name, got {material!r}")
        drips.append(Drip(xy, height, rate, diameter, material))
    return drips
