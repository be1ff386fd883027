"""Rain fog: the drops beyond the simulated range, as a continuous medium (optional, docs/design.md §7).

Beyond ``far_m`` drops are far below a pixel, so they are not drawn one by one. Their
effect is the limit of the field's energy-preserving thinning: along a ray, drops cover the
fraction ``β dz`` of the background per metre, with ``β = n π E[r²]`` (the coverage rate of
:func:`compositor.rain.drops.rain_optical_depth`), and where they cover it they show their
radiance ``E``. Over a long path the covered fractions compound (Beer–Lambert), so a pixel
whose surface lies at depth ``z`` behind ``far_m`` gets

    C = C_bg T + E_fog (1 - T),   T = exp(-β (z - far_m)).

``β`` uses the geometric cross-section (extinction efficiency 1, not the far-field value 2):
the diffracted half of the extinction goes into a forward cone of a few milliradians that
stays inside the pixel a camera images it through, so it does not dim the background.
With this choice the visibility (Koschmieder, 3.9 / β) is ~3 km at 25 mm/h and ~1.2 km at
100 mm/h, the order of magnitude reported for heavy rain.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SettingsError
from .drops import D_MAX_MM, D_MIN_MM, mean_squared_radius_m2, number_density_per_m3


def rain_extinction_per_m(
    rain_rate_mm_h: float, d_min_mm: float = D_MIN_MM, d_max_mm: float = D_MAX_MM
) -> float:
    """Coverage rate ``β = n π E[r²]`` [1/m] of the Marshall–Palmer drops."""
    n = number_density_per_m3(rain_rate_mm_h, d_min_mm, d_max_mm)
    return n * math.pi * mean_squared_radius_m2(rain_rate_mm_h, d_min_mm, d_max_mm)


def rain_fog_transmittance(
    depth_m: np.ndarray,
    rain_rate_mm_h: float,
    far_m: float,
    *,
    sky_depth_m: float = 1000.0,
    d_min_mm: float = D_MIN_MM,
    d_max_mm: float = D_MAX_MM,
) -> np.ndarray:
    """Fraction ``T`` (same shape as ``depth_m``) of the background seen through far rain.

    Parameters
    ----------
    depth_m : ndarray
        Planar depth of the scene per pixel [m]; NaN, inf or <= 0 (no surface, docs/design.md §3)
        is treated as ``sky_depth_m``.
    rain_rate_mm_h : float
    far_m : float
        Where the drawn drop field ends; depths up to it have ``T = 1``.
    sky_depth_m : float
        How far rain extends in front of the sky (our choice: 1 km, a rain cell's scale).
    """
    if not (far_m > 0.0 and sky_depth_m > 0.0) or not math.isfinite(sky_depth_m):
        raise SettingsError(f"fog distances must be positive, got far={far_m}, sky={sky_depth_m}")
    z = np.asarray(depth_m, dtype=np.float64)
    z = np.where(np.isfinite(z) & (z > 0.0), np.minimum(z, sky_depth_m), sky_depth_m)
    beta = rain_extinction_per_m(rain_rate_mm_h, d_min_mm, d_max_mm)
    return np.exp(-beta * np.maximum(z - float(far_m), 0.0))


def fog_radiance(appearance) -> np.ndarray:
    """Mean drop radiance ``E_fog`` (3,) of a streak database: texels weighted by coverage.

    Far drops are seen from every elevation of the table and in every phase, so all layers
    are averaged.
    """
    w = np.asarray(appearance.coverage, dtype=np.float64)
    total = float(w.sum())
    if total <= 0.0:
        return np.zeros(3)
    return np.einsum("lhw,lhwc->c", w, np.asarray(appearance.textures, np.float64)) / total
