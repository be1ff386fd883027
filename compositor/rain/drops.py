"""Rain drop sizes and fall speeds (docs/design.md §7).

* Sizes: Marshall & Palmer (1948), ``n(D) = N0 exp(-Lambda D)`` drops per m^3 per mm of
  diameter, ``Lambda = 4.1 R^-0.21`` mm^-1 for a rain rate ``R`` in mm/h.
* Fall speed: Atlas, Srivastava & Sekhon (1973), ``v(D) = 9.65 - 10.3 exp(-0.6 D)`` m/s,
  D in mm (a fit to Gunn & Kinzer 1949).

The distribution is truncated to ``[D_MIN_MM, D_MAX_MM]``:

* ``D_MIN_MM = 0.5``: below ~0.5 mm the Atlas fit departs from Gunn & Kinzer's measurements
  (0.3 mm: 1.05 vs 1.17 m/s measured; it reaches zero at 0.11 mm), Marshall–Palmer is known to
  overestimate the number of small drops (Ulbrich 1983), and such drops are sub-pixel and nearly
  invisible at any distance a camera resolves them.
* ``D_MAX_MM = 6.0``: larger drops break up aerodynamically (Pruppacher & Klett 1997, §10.3.5);
  Gunn & Kinzer's largest drop is 5.8 mm.
"""

from __future__ import annotations

import math

import numpy as np

from .._constants import (
    ATLAS_A_M_S,
    ATLAS_B_M_S,
    ATLAS_C_PER_MM,
    MARSHALL_PALMER_LAMBDA_COEFF_PER_MM,
    MARSHALL_PALMER_LAMBDA_EXPONENT,
    MARSHALL_PALMER_N0_PER_M3_MM,
)
from ..errors import SettingsError

#: Smallest drop diameter simulated [mm] (see the module docstring for why).
D_MIN_MM: float = 0.5
#: Largest drop diameter simulated [mm] (aerodynamic break-up above ~6 mm).
D_MAX_MM: float = 6.0

#: Gunn & Kinzer (1949) measured terminal speeds [m/s] at diameters [mm] (Table 2, a subset).
GUNN_KINZER_DIAMETER_MM: tuple[float, ...] = (1.0, 2.0, 4.0, 5.8)
GUNN_KINZER_SPEED_M_S: tuple[float, ...] = (4.03, 6.49, 8.83, 9.17)


def _check_rate(rain_rate_mm_h: float) -> float:
    r = float(rain_rate_mm_h)
    if not math.isfinite(r) or r <= 0.0:
        raise SettingsError(f"--rain-rate must be a positive number of mm/h, got {rain_rate_mm_h}")
    return r


def _check_range(d_min_mm: float, d_max_mm: float) -> tuple[float, float]:
    a, b = float(d_min_mm), float(d_max_mm)
    if not (0.0 < a < b) or not math.isfinite(b):
        raise SettingsError(f"drop diameter range must satisfy 0 < d_min < d_max, got {a}, {b} mm")
    return a, b


def marshall_palmer_lambda_per_mm(rain_rate_mm_h: float) -> float:
    """Marshall–Palmer slope ``Lambda = 4.1 R^-0.21`` [mm^-1] for rain rate ``R`` [mm/h]."""
    r = _check_rate(rain_rate_mm_h)
    return MARSHALL_PALMER_LAMBDA_COEFF_PER_MM * r**MARSHALL_PALMER_LAMBDA_EXPONENT


def number_density_per_m3(
    rain_rate_mm_h: float, d_min_mm: float = D_MIN_MM, d_max_mm: float = D_MAX_MM
) -> float:
    """Drops per cubic metre, ``∫ n(D) dD`` over ``[d_min_mm, d_max_mm]``."""
    lam = marshall_palmer_lambda_per_mm(rain_rate_mm_h)
    a, b = _check_range(d_min_mm, d_max_mm)
    return MARSHALL_PALMER_N0_PER_M3_MM / lam * (math.exp(-lam * a) - math.exp(-lam * b))


def _exp_integral(k: float, a: float, b: float) -> float:
    """``∫_a^b exp(-k D) dD``."""
    return (math.exp(-k * a) - math.exp(-k * b)) / k


def drop_flux_per_m2_s(
    rain_rate_mm_h: float, d_min_mm: float = D_MIN_MM, d_max_mm: float = D_MAX_MM
) -> float:
    """Drops crossing a horizontal square metre per second, ``∫ n(D) v(D) dD``.

    With ``v(D) = A - B exp(-C D)`` the integral is closed-form.
    """
    lam = marshall_palmer_lambda_per_mm(rain_rate_mm_h)
    a, b = _check_range(d_min_mm, d_max_mm)
    return MARSHALL_PALMER_N0_PER_M3_MM * (
        ATLAS_A_M_S * _exp_integral(lam, a, b) - ATLAS_B_M_S * _exp_integral(lam + ATLAS_C_PER_MM, a, b)
    )


def mean_terminal_speed_m_s(
    rain_rate_mm_h: float, d_min_mm: float = D_MIN_MM, d_max_mm: float = D_MAX_MM
) -> float:
    """Number-weighted mean fall speed of the drops in the air, ``∫ n v dD / ∫ n dD`` [m/s].

    The ratio of :func:`drop_flux_per_m2_s` to :func:`number_density_per_m3`, both closed-form;
    the Atlas fit is positive over the simulated range (2.02 m/s at 0.5 mm), so its clipping
    at 0 plays no part.
    """
    return drop_flux_per_m2_s(rain_rate_mm_h, d_min_mm, d_max_mm) / number_density_per_m3(
        rain_rate_mm_h, d_min_mm, d_max_mm
    )


def terminal_speed_m_s(diameter_mm: np.ndarray | float) -> np.ndarray:
    """Atlas et al. (1973) terminal fall speed [m/s] of drops of diameter ``diameter_mm`` [mm].

    Parameters
    ----------
    diameter_mm : array_like
        Equivalent-sphere diameters [mm]; the fit is meant for ~0.5–6 mm.

    Returns
    -------
    ndarray
        Speeds [m/s], same shape; clipped at 0 (the fit goes negative below 0.11 mm).
    """
    d = np.asarray(diameter_mm, dtype=np.float64)
    return np.maximum(ATLAS_A_M_S - ATLAS_B_M_S * np.exp(-ATLAS_C_PER_MM * d), 0.0)


def diameter_pdf_per_mm(
    diameter_mm: np.ndarray,
    rain_rate_mm_h: float,
    *,
    d_min_mm: float = D_MIN_MM,
    d_max_mm: float = D_MAX_MM,
    flux_weighted: bool = False,
) -> np.ndarray:
    """Probability density [mm^-1] of drop diameter: ``n(D)`` (or ``n(D) v(D)``), normalised."""
    lam = marshall_palmer_lambda_per_mm(rain_rate_mm_h)
    a, b = _check_range(d_min_mm, d_max_mm)
    d = np.asarray(diameter_mm, dtype=np.float64)
    n = MARSHALL_PALMER_N0_PER_M3_MM * np.exp(-lam * d)
    if flux_weighted:
        dens = n * terminal_speed_m_s(d) / drop_flux_per_m2_s(rain_rate_mm_h, a, b)
    else:
        dens = n / number_density_per_m3(rain_rate_mm_h, a, b)
    return np.where((d >= a) & (d <= b), dens, 0.0)


def diameter_cdf(
    diameter_mm: np.ndarray,
    rain_rate_mm_h: float,
    *,
    d_min_mm: float = D_MIN_MM,
    d_max_mm: float = D_MAX_MM,
    flux_weighted: bool = False,
) -> np.ndarray:
    """Cumulative distribution of drop diameter (closed form), for goodness-of-fit tests."""
    a, b = _check_range(d_min_mm, d_max_mm)
    d = np.clip(np.asarray(diameter_mm, dtype=np.float64), a, b)
    lam = marshall_palmer_lambda_per_mm(rain_rate_mm_h)
    ea = np.exp(-lam * a)
    if not flux_weighted:
        return (ea - np.exp(-lam * d)) / (ea - math.exp(-lam * b))
    k = lam + ATLAS_C_PER_MM
    part = ATLAS_A_M_S * (ea - np.exp(-lam * d)) / lam - ATLAS_B_M_S * (math.exp(-k * a) - np.exp(-k * d)) / k
    return part * MARSHALL_PALMER_N0_PER_M3_MM / drop_flux_per_m2_s(rain_rate_mm_h, a, b)


def sample_diameters_mm(
    rng: np.random.Generator,
    n: int,
    rain_rate_mm_h: float,
    *,
    d_min_mm: float = D_MIN_MM,
    d_max_mm: float = D_MAX_MM,
    flux_weighted: bool = False,
) -> np.ndarray:
    """Draw drop diameters [mm] from the truncated Marshall–Palmer distribution.

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int
        Number of diameters.
    rain_rate_mm_h : float
    d_min_mm, d_max_mm : float
        Truncation.
    flux_weighted : bool
        False: the drops in a volume, pdf ∝ n(D). True: the drops crossing a surface (what hits
        the ground), pdf ∝ n(D) v(D); sampled by rejection from n(D) with acceptance
        v(D) / v(d_max) (v is increasing).

    Returns
    -------
    (n,) float64
    """
    lam = marshall_palmer_lambda_per_mm(rain_rate_mm_h)
    a, b = _check_range(d_min_mm, d_max_mm)
    n = int(n)
    if n < 0:
        raise SettingsError(f"number of drops must be >= 0, got {n}")

    def truncated_exponential(m: int) -> np.ndarray:
        u = rng.random(m)
        ea, eb = math.exp(-lam * a), math.exp(-lam * b)
        return -np.log(ea - u * (ea - eb)) / lam

    if not flux_weighted:
        return truncated_exponential(n)
    v_max = float(terminal_speed_m_s(b))
    out = np.empty(n)
    filled = 0
    while filled < n:
        m = max(2 * (n - filled), 64)
        d = truncated_exponential(m)
        keep = d[rng.random(m) * v_max < terminal_speed_m_s(d)]
        take = min(keep.size, n - filled)
        out[filled : filled + take] = keep[:take]
        filled += take
    return out


def mean_squared_radius_m2(
    rain_rate_mm_h: float, d_min_mm: float = D_MIN_MM, d_max_mm: float = D_MAX_MM
) -> float:
    """``E[r^2]`` [m^2] of the drops in a volume (r = D / 2), closed form."""
    lam = marshall_palmer_lambda_per_mm(rain_rate_mm_h)
    a, b = _check_range(d_min_mm, d_max_mm)

    def antiderivative(d: float) -> float:  # ∫ D^2 e^{-lam D} dD
        return -math.exp(-lam * d) * (d * d / lam + 2 * d / lam**2 + 2 / lam**3)

    m2_mm2 = (antiderivative(b) - antiderivative(a)) / _exp_integral(lam, a, b)
    return m2_mm2 * 0.25e-6


def rain_optical_depth(
    rain_rate_mm_h: float,
    depth_range_m: float,
    d_min_mm: float = D_MIN_MM,
    d_max_mm: float = D_MAX_MM,
) -> float:
    """Expected fraction of a pixel covered by drop discs along ``depth_range_m`` of its ray.

    A pinhole pixel's cone holds ``n z^2 dz / (fx fy)`` drops between z and z + dz, each
    covering ``pi r^2 fx fy / z^2`` pixels, so the expected (instantaneous, equivalently
    exposure-averaged) coverage is ``n pi E[r^2] dz``: proportional to the depth range, not to
    the distance. This is what the field's level of detail must preserve.
    """
    n = number_density_per_m3(rain_rate_mm_h, d_min_mm, d_max_mm)
    return n * math.pi * mean_squared_radius_m2(rain_rate_mm_h, d_min_mm, d_max_mm) * float(depth_range_m)
