"""Sampling splash droplets from the EGSR07 model, vectorised over many impacts (§6.1).

The procedure follows docs/design.md §5 exactly:

1. A splash has 18 azimuth sectors of 20° (edges at multiples of 20°, centres at
   ±10°, ±30°, ..., ±170°), the bins the counts were fitted in (EGSR07 §5.2). Each
   sector's count is ``N = round(Gaussian(mu_N, sigma_N))`` clipped at 0, with the
   surfaces at the sector centre (mirrored, ``M(a, -p) = M(a, p)``).
2. A sector's N droplets are spread over its sub-bins (default 5°, EGSR07 §6.1) in
   proportion to ``max(mu_N, 0)`` at the sub-bin centres (a multinomial draw, made as one
   categorical draw per droplet: the same law).
3. Each droplet takes ``phi`` uniform inside its sub-bin, speed
   ``v ~ Gaussian(mu_v, sigma_v)`` truncated to ``v > 0`` (mm/s), elevation
   ``theta ~ GEV(mu_theta, sigma_theta, shape_theta)`` (EGSR07 appendix; scipy's
   ``genextreme`` with ``c = -shape``), all at its own sub-bin centre.
4. Initial direction ``cos(th) (cos(ph) x + sin(ph) y) + sin(th) (-d)`` in the local
   frame (:func:`local_frame`). A direction into the surface (``. n <= 0``) is redrawn
   (phi within its sub-bin and theta) up to ``max_resample`` times, then dropped and
   counted in :attr:`SplashSample.n_dropped`.

Drop factors (EGSR07 §3.3): the counts' mean and spread scale with ``(V / V_ref)^2``
(Stow & Stainer 1977); droplet speeds and angles are not scaled (the model has no data on
it). Above the measured 50° the surfaces are held at 50° and the counts fade with
``cos^2`` to zero at :data:`~compositor._constants.SPLASH_FADE_END_INCLINATION_DEG`
(:func:`inclination_fade`). Droplet radii are log-normal (:func:`sample_droplet_radii`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from .._constants import (
    REFERENCE_DROP_RADIUS_M,
    REFERENCE_IMPACT_SPEED_M_S,
    SPLASH_DROPLET_LOG_SIGMA,
    SPLASH_DROPLET_MEDIAN_RADIUS_RATIO,
    SPLASH_FADE_END_INCLINATION_DEG,
    SPLASH_MAX_MEASURED_INCLINATION_DEG,
    SPLASH_SECTOR_DEG,
    SPLASH_SUBBIN_DEG,
)
from ..errors import SettingsError
from .model import SplashMaterial

#: Number of 20° sectors around a splash.
N_SECTORS = int(round(360.0 / SPLASH_SECTOR_DEG))

#: Threshold below which the in-surface component of the normal is treated as zero (the
#: impact is head-on and the azimuth reference is arbitrary).
_HEAD_ON_EPS = 1.0e-9

#: |shape| below which the GEV is sampled as its Gumbel limit.
_GUMBEL_EPS = 1.0e-9


@dataclass(frozen=True)
class SplashSample:
    """M droplets from E impacts, flat arrays indexed by droplet.

    Attributes
    ----------
    event : (M,) int64
        Index of the impact each droplet belongs to, non-decreasing.
    droplet : (M,) int64
        Index of the droplet within its impact (0, 1, ...).
    phi_deg : (M,) float64
        Azimuth in (-180°, 180°], from x_hat about -d (x_hat: down-slope, EGSR07 phi = 0).
    theta_deg : (M,) float64
        Elevation from the plane perpendicular to the fall direction d, positive toward -d.
    speed_m_s : (M,) float64
        Initial speed.
    velocity_local_m_s : (M, 3) float64
        Initial velocity in (x_hat, y_hat, -d) coordinates.
    velocity_m_s : (M, 3) float64
        Initial velocity in the caller's frame (camera frame) when ``normal`` and
        ``fall_direction`` were given, else the same array as ``velocity_local_m_s``.
    radius_m : (M,) float64
        Droplet radius (log-normal, :func:`sample_droplet_radii`).
    n_events : int
        Number of impacts E (some may have no droplets).
    n_dropped : int
        Droplets whose direction still pointed into the surface after resampling.
    """

    event: np.ndarray
    droplet: np.ndarray
    phi_deg: np.ndarray
    theta_deg: np.ndarray
    speed_m_s: np.ndarray
    velocity_local_m_s: np.ndarray
    velocity_m_s: np.ndarray
    radius_m: np.ndarray
    n_events: int
    n_dropped: int

    @property
    def n_droplets(self) -> int:
        """Total number of droplets M."""
        return int(self.event.size)

    def counts_per_event(self) -> np.ndarray:
        """(E,) int64 number of droplets of each impact."""
        return np.bincount(self.event, minlength=self.n_events).astype(np.int64)


# ---------------------------------------------------------------------- geometry
def local_frame(normal, fall_direction):
    """The EGSR07 local frame of each impact (docs/design.md §4).

    Parameters
    ----------
    normal : (E, 3) or (3,) array_like
        Surface normal (any length > 0), oriented out of the surface.
    fall_direction : (E, 3) or (3,) array_like
        Velocity direction of the drop relative to the surface (any length > 0); with wind
        or a moving surface this is the relative impact direction (EGSR07 §6.1).

    Returns
    -------
    x_hat : (E, 3) ndarray
        Unit component of n perpendicular to d: the down-slope direction, phi = 0. For a
        head-on impact (n parallel to -d) an arbitrary fixed unit vector perpendicular to d.
    y_hat : (E, 3) ndarray
        ``(-d) x x_hat``.
    minus_d : (E, 3) ndarray
        Unit vector opposite to the fall direction.
    alpha_deg : (E,) ndarray
        Inclination, the angle between n and -d, in [0°, 180°].
    """
    n = np.atleast_2d(np.asarray(normal, float))
    d = np.atleast_2d(np.asarray(fall_direction, float))
    n, d = np.broadcast_arrays(n, d)
    if n.shape[-1] != 3:
        raise SettingsError(f"normal and fall_direction must be (E, 3) arrays, got {n.shape}")
    n_len = np.linalg.norm(n, axis=1)
    d_len = np.linalg.norm(d, axis=1)
    if not (np.all(n_len > 0) and np.all(d_len > 0)):
        raise SettingsError("normal and fall_direction must be non-zero vectors")
    if not (np.all(np.isfinite(n)) and np.all(np.isfinite(d))):
        raise SettingsError("normal and fall_direction must be finite")
    n = n / n_len[:, None]
    minus_d = -d / d_len[:, None]
    cos_a = np.clip(np.einsum("ij,ij->i", n, minus_d), -1.0, 1.0)
    perp = n - cos_a[:, None] * minus_d
    perp_len = np.linalg.norm(perp, axis=1)
    head_on = perp_len < _HEAD_ON_EPS
    x_hat = np.empty_like(n)
    ok = ~head_on
    x_hat[ok] = perp[ok] / perp_len[ok, None]
    if np.any(head_on):
        # Any perpendicular works (the head-on splash is isotropic); take the world axis
        # least aligned with d and project it, so the choice is deterministic.
        md = minus_d[head_on]
        axis = np.eye(3)[np.argmin(np.abs(md), axis=1)]
        v = axis - np.einsum("ij,ij->i", axis, md)[:, None] * md
        x_hat[head_on] = v / np.linalg.norm(v, axis=1)[:, None]
    y_hat = np.cross(minus_d, x_hat)
    alpha_deg = np.degrees(np.arctan2(perp_len, cos_a))
    return x_hat, y_hat, minus_d, alpha_deg


def inclination_fade(alpha_deg) -> np.ndarray:
    """Factor on the droplet count above the measured inclinations.

    1 for alpha <= 50° (EGSR07 §4.3), ``cos^2(pi/2 (alpha - 50) / (90 - 50))`` up to
    :data:`~compositor._constants.SPLASH_FADE_END_INCLINATION_DEG` (90°), 0 beyond: a
    smooth fade to grazing incidence. An assumption; the paper measured up to 50° and says
    only that splashes beyond are "not visually prominent".

    Parameters
    ----------
    alpha_deg : array_like
        Inclination [deg].

    Returns
    -------
    ndarray
        Same shape, in [0, 1].
    """
    a = np.asarray(alpha_deg, float)
    lo, hi = SPLASH_MAX_MEASURED_INCLINATION_DEG, SPLASH_FADE_END_INCLINATION_DEG
    t = np.clip((a - lo) / (hi - lo), 0.0, 1.0)
    return np.cos(0.5 * np.pi * t) ** 2 * (a < hi)


def sector_centres_deg() -> np.ndarray:
    """(18,) centres of the 20° count sectors: -170°, -150°, ..., 170°."""
    return -180.0 + SPLASH_SECTOR_DEG * (np.arange(N_SECTORS) + 0.5)


def _subbins_per_sector(subbin_deg: float) -> int:
    k = SPLASH_SECTOR_DEG / float(subbin_deg)
    if not (subbin_deg > 0 and abs(k - round(k)) < 1e-9 and round(k) >= 1):
        raise SettingsError(
            f"subbin_deg must divide the {SPLASH_SECTOR_DEG:g} deg sector evenly "
            f"(e.g. 20, 10, 5, 4, 2.5, 1), got {subbin_deg}"
        )
    return int(round(k))


# ---------------------------------------------------------------------- distributions
def sample_truncated_normal(mean, std, rng: np.random.Generator) -> np.ndarray:
    """Gaussian(mean, std) truncated to values > 0.

    Rejection (redraw the few values <= 0) while it is cheap, then inversion for whatever
    is left, so it is exact for any mean/std and fast for splash speeds (mean/std ~ 4).

    Parameters
    ----------
    mean, std : (M,) array_like
        Parameters of the untruncated Gaussian (std > 0).
    rng : numpy.random.Generator

    Returns
    -------
    (M,) ndarray
        Samples, all > 0.
    """
    mean = np.asarray(mean, float)
    std = np.asarray(std, float)
    mean, std = (np.ascontiguousarray(x).reshape(-1) for x in np.broadcast_arrays(mean, std))
    v = mean + std * rng.standard_normal(mean.shape)
    return _redraw_nonpositive(v, lambda i: (mean[i], std[i]), rng)


def _redraw_nonpositive(v, params, rng: np.random.Generator) -> np.ndarray:
    """Redraw, in place, the values ``v = mean + std z`` that are <= 0 from the law truncated
    to ``v > 0`` (see :func:`sample_truncated_normal`). ``params(i)`` gives ``(mean, std)``
    at the indices ``i`` (only called when some value is <= 0). Returns ``v``."""
    bad = np.flatnonzero(v <= 0)
    if bad.size == 0:
        return v
    mean, std = params(bad)
    pending = np.arange(bad.size)
    for _ in range(3):
        if pending.size == 0:
            return v
        draw = mean[pending] + std[pending] * rng.standard_normal(pending.size)
        v[bad[pending]] = draw
        pending = pending[draw <= 0]
    if pending.size:
        # Upper-tail inversion v = mu - sigma ndtri(q), q ~ U(0, P(V > 0)): accurate even when
        # the truncation point lies far in the lower tail.
        mu, sd = mean[pending], std[pending]
        q = np.maximum(rng.random(pending.size) * special.ndtr(mu / sd), np.finfo(float).tiny)
        v[bad[pending]] = np.maximum(mu - sd * special.ndtri(q), np.finfo(float).tiny)
    return v


def sample_gev(loc, scale, shape, rng: np.random.Generator) -> np.ndarray:
    """Generalised extreme value samples, EGSR07 appendix eq. 4, by inversion.

    ``F(x) = exp(-(1 + shape z)^(-1/shape))``, ``z = (x - loc)/scale``; this is scipy's
    ``genextreme(c=-shape, loc, scale)``; shape -> 0 is the Gumbel limit.

    Parameters
    ----------
    loc, scale, shape : (M,) array_like
    rng : numpy.random.Generator

    Returns
    -------
    (M,) ndarray
    """
    loc = np.asarray(loc, float)
    scale = np.asarray(scale, float)
    shape = np.asarray(shape, float)
    u = rng.random(np.broadcast(loc, scale, shape).shape)
    return _gev_from_uniform(u, loc, scale, shape, bool(np.any(np.abs(shape) < _GUMBEL_EPS)))


def _gev_from_uniform(u, loc, scale, shape, gumbel: bool) -> np.ndarray:
    """GEV quantiles at uniforms ``u`` in [0, 1) (see :func:`sample_gev`); ``gumbel`` says
    whether some ``|shape|`` is below ``_GUMBEL_EPS`` (those take the Gumbel limit)."""
    y = -np.log(np.maximum(u, np.finfo(float).tiny))  # Exp(1)
    log_y = np.log(y, out=y)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        if not gumbel:
            z = np.expm1(-shape * log_y) / shape
        else:
            small = np.abs(shape) < _GUMBEL_EPS
            safe = np.where(small, 1.0, shape)
            z = np.where(small, -log_y, np.expm1(-safe * log_y) / safe)
    z *= scale
    z += loc
    return z


def _gather(table, index, out):
    """``out[:] = table[index]`` for indices known to be in range. ``mode="clip"`` lets numpy
    write straight into ``out`` (the default bounds check goes through a buffer), about
    twice as fast on the sampler's small tables."""
    return np.take(table, index, out=out, mode="clip")


#: Table step of :func:`_sincos`: 2 pi / 1024, so the remainder |d| <= pi / 1024.
_SINCOS_STEPS = 1024
_SINCOS_STEP = 2.0 * np.pi / _SINCOS_STEPS
_SINCOS_TABLE = (
    np.sin(_SINCOS_STEP * np.arange(_SINCOS_STEPS)),
    np.cos(_SINCOS_STEP * np.arange(_SINCOS_STEPS)),
)


def _sincos(x_rad, out=None, tmp=None, idx=None):
    """``(sin x, cos x)`` to float64 accuracy, 2-3x faster than ``np.sin`` plus ``np.cos``.

    ``x = k h + d`` with h = 2 pi / 1024: tabulated sin/cos of ``k h`` and Taylor series of
    ``d`` (|d| <= pi / 1024, so the first omitted terms, d^7 / 7! and d^6 / 6!, are below
    1e-18), combined by the angle-addition formulas.

    Parameters
    ----------
    x_rad : (M,) ndarray
        Finite angles [rad].
    out : (sin, cos), two (M,) float64 ndarrays, optional
        Where to write the results.
    tmp : five (M,) float64 ndarrays, optional
        Scratch space (none of them ``x_rad`` or in ``out``); allocated when not given.
    idx : (M,) intp ndarray, optional
        Scratch space for the table index.

    Returns
    -------
    sin, cos : (M,) ndarray
    """
    n = x_rad.shape
    s_out, c_out = (np.empty(n), np.empty(n)) if out is None else out
    k, d, d2, p, q = [np.empty(n) for _ in range(5)] if tmp is None else tmp
    idx = np.empty(n, np.intp) if idx is None else idx
    np.multiply(x_rad, 1.0 / _SINCOS_STEP, out=k)
    np.rint(k, out=k)
    np.copyto(idx, k, casting="unsafe")
    np.bitwise_and(idx, _SINCOS_STEPS - 1, out=idx)  # k mod 1024, also for negative k
    np.multiply(k, _SINCOS_STEP, out=d)
    np.subtract(x_rad, d, out=d)
    np.multiply(d, d, out=d2)
    np.multiply(d2, -1.0 / 20.0, out=p)  # sin d = d (1 - d2/6 (1 - d2/20))
    p += 1.0
    p *= d2
    p *= -1.0 / 6.0
    p += 1.0
    p *= d
    np.multiply(d2, -1.0 / 12.0, out=q)  # cos d = 1 - d2/2 (1 - d2/12)
    q += 1.0
    q *= d2
    q *= -0.5
    q += 1.0
    s0, c0 = _gather(_SINCOS_TABLE[0], idx, k), _gather(_SINCOS_TABLE[1], idx, d)
    np.multiply(s0, q, out=s_out)
    s_out += np.multiply(c0, p, out=d2)
    np.multiply(c0, q, out=c_out)
    c_out -= np.multiply(s0, p, out=d2)
    return s_out, c_out


def sample_droplet_radii(drop_radius_m, rng: np.random.Generator) -> np.ndarray:
    """Log-normal droplet radii whose median scales with the impacting drop's radius.

    median = :data:`~compositor._constants.SPLASH_DROPLET_MEDIAN_RADIUS_RATIO` x a0
    (0.1 a0), log-sigma :data:`~compositor._constants.SPLASH_DROPLET_LOG_SIGMA` (0.5);
    see those constants for the sources and the assumption.

    Parameters
    ----------
    drop_radius_m : (M,) array_like
        Radius a0 of the impacting drop of each droplet [m].
    rng : numpy.random.Generator

    Returns
    -------
    (M,) ndarray
        Radii [m].
    """
    a0 = np.asarray(drop_radius_m, float)
    return _lognormal_radii(rng.standard_normal(a0.shape), a0)


def _lognormal_radii(z, drop_radius_m, out=None) -> np.ndarray:
    """Droplet radii ``0.1 a0 exp(0.5 z)`` (see :func:`sample_droplet_radii`) of standard
    normals ``z`` (M,), with ``drop_radius_m`` (M,) or scalar; into ``out`` when given."""
    r = np.multiply(z, SPLASH_DROPLET_LOG_SIGMA, out=out)
    np.exp(r, out=r)
    r *= drop_radius_m
    r *= SPLASH_DROPLET_MEDIAN_RADIUS_RATIO
    return r


# ---------------------------------------------------------------------- the sampler
def _per_event(value, n_events: int, name: str) -> np.ndarray:
    arr = np.asarray(value, float)
    if arr.ndim == 0:
        arr = np.full(n_events, float(arr))
    arr = arr.reshape(-1)
    if arr.size != n_events:
        raise SettingsError(f"{name} must be a scalar or have one value per impact ({n_events})")
    if not np.all(np.isfinite(arr)):
        raise SettingsError(f"{name} must be finite")
    return arr


def _surfaces_on_grid(material: SplashMaterial, alpha_deg, phi_deg, keys) -> dict:
    a = np.asarray(alpha_deg, float)[:, None]
    p = np.asarray(phi_deg, float)[None, :]
    return {k: material.evaluate(k, a, p) for k in keys}


def sample_splashes(
    material: SplashMaterial,
    alpha_deg,
    rng: np.random.Generator,
    *,
    n_events: int | None = None,
    normal=None,
    fall_direction=None,
    impact_speed_m_s=REFERENCE_IMPACT_SPEED_M_S,
    drop_radius_m=REFERENCE_DROP_RADIUS_M,
    subbin_deg: float = SPLASH_SUBBIN_DEG,
    density_scale: float = 1.0,
    max_resample: int = 4,
    backend: str = "kernel",
) -> SplashSample:
    """Sample the droplets of E splashes at once (EGSR07 §6.1, docs/design.md §5).

    Parameters
    ----------
    material : SplashMaterial
        The splash model.
    alpha_deg : float or (E,) array_like or None
        Inclination of each impact [deg]. A scalar needs ``n_events``. May be None when
        ``normal`` and ``fall_direction`` are given (alpha is then computed from them).
    rng : numpy.random.Generator
        The only source of randomness.
    n_events : int, optional
        Number of impacts E when ``alpha_deg`` is a scalar.
    normal, fall_direction : (E, 3) array_like, optional
        Surface normal and relative fall direction of each impact in the caller's frame
        (e.g. the camera frame). When given, the local frame comes from
        :func:`local_frame` and ``velocity_m_s`` is expressed in the caller's frame.
    impact_speed_m_s : float or (E,) array_like
        Impact speed V; counts scale with ``(V / V_ref)^2`` (SS77, EGSR07 §3.3).
    drop_radius_m : float or (E,) array_like
        Impacting drop radius a0; sets the droplet-radius median.
    subbin_deg : float
        Azimuth sub-bin width Δφ (EGSR07 §6.1 uses 5°); must divide 20°.
    density_scale : float
        Extra factor on the counts' mean and spread (a render-budget control; 1 = physical).
    max_resample : int
        How often a direction into the surface is redrawn before it is dropped.
    backend : {"kernel", "numpy"}
        ``"kernel"``: the compiled per-droplet passes (:mod:`._sampler_kernels`, numba);
        ``"numpy"``: the vectorised numpy reference. Both take the same uniforms in the same
        order and redraw with the same numpy code, so they draw from the same laws with the
        same random stream; they differ in rounding (~1e-6 relative in speed and elevation).

    Returns
    -------
    SplashSample

    Raises
    ------
    SettingsError
        For inconsistent or out-of-range arguments.
    """
    if not isinstance(rng, np.random.Generator):
        raise SettingsError("rng must be a numpy.random.Generator")
    if (normal is None) != (fall_direction is None):
        raise SettingsError("give both normal and fall_direction, or neither")
    frame = None
    if normal is not None:
        x_hat, y_hat, minus_d, alpha_frame = local_frame(normal, fall_direction)
        frame = (x_hat, y_hat, minus_d)
        if n_events is not None and n_events != alpha_frame.size:
            raise SettingsError("n_events does not match the number of normals")
        if alpha_deg is not None:
            given = _per_event(alpha_deg, alpha_frame.size, "alpha_deg")
            if not np.allclose(given, alpha_frame, atol=1e-6):
                raise SettingsError("alpha_deg disagrees with normal/fall_direction; omit it")
        alpha = alpha_frame
    else:
        if alpha_deg is None:
            raise SettingsError("alpha_deg is required without normal/fall_direction")
        a = np.asarray(alpha_deg, float)
        if a.ndim == 0:
            if n_events is None:
                raise SettingsError("n_events is required when alpha_deg is a scalar")
            alpha = _per_event(a, int(n_events), "alpha_deg")
        else:
            alpha = a.reshape(-1)
            if n_events is not None and n_events != alpha.size:
                raise SettingsError("n_events does not match the length of alpha_deg")
            alpha = _per_event(alpha, alpha.size, "alpha_deg")
    n_ev = int(alpha.size)
    if n_ev < 0:
        raise SettingsError("n_events must be >= 0")
    if np.any(alpha < 0) or np.any(alpha > 180):
        raise SettingsError("alpha_deg must lie in [0, 180] deg")
    speed_in = _per_event(impact_speed_m_s, n_ev, "impact_speed_m_s")
    a0 = _per_event(drop_radius_m, n_ev, "drop_radius_m")
    if np.any(speed_in < 0) or np.any(a0 <= 0):
        raise SettingsError("impact_speed_m_s must be >= 0 and drop_radius_m > 0")
    if not (np.isfinite(density_scale) and density_scale >= 0):
        raise SettingsError(f"density_scale must be >= 0, got {density_scale}")
    if int(max_resample) < 0:
        raise SettingsError("max_resample must be >= 0")
    if backend not in SAMPLER_BACKENDS:
        raise SettingsError(f"backend must be one of {', '.join(SAMPLER_BACKENDS)}, got {backend!r}")
    k_sub = _subbins_per_sector(subbin_deg)

    # Per-event count scale: impact speed (SS77), user density, fade above 50 deg.
    count_scale = (speed_in / REFERENCE_IMPACT_SPEED_M_S) ** 2 * density_scale
    count_scale = count_scale * inclination_fade(alpha)
    alpha_eval = np.clip(alpha, 0.0, SPLASH_MAX_MEASURED_INCLINATION_DEG)
    unique_alpha, inv = np.unique(alpha_eval, return_inverse=True)
    inv = inv.reshape(-1)

    # 1. Per-sector counts at the sector centres.
    sec = _surfaces_on_grid(material, unique_alpha, sector_centres_deg(), ("mu_N", "sigma_N"))
    mu_n = sec["mu_N"][inv] * count_scale[:, None]  # (E, 18)
    sd_n = sec["sigma_N"][inv] * count_scale[:, None]
    counts = np.rint(mu_n + sd_n * rng.standard_normal(mu_n.shape))
    counts = np.clip(counts, 0, None).astype(np.int64)

    # 2.-4. Per droplet, in cache-sized blocks written into the output arrays.
    tables = _BinTables.build(material, unique_alpha, inv, subbin_deg, k_sub)
    if backend == "kernel":
        from . import _sampler_kernels  # numba: loaded (compiled or read from its cache) on first use

        event, sector = _sampler_kernels.expand_counts(counts)
    else:
        event = np.repeat(np.arange(n_ev, dtype=np.int64), counts.sum(axis=1))
        sector = np.repeat(np.tile(np.arange(N_SECTORS, dtype=np.intp), n_ev), counts.reshape(-1))
    m = event.size
    one_alpha = unique_alpha.size == 1 and bool(np.all(alpha == alpha[0]))
    a_rad = np.radians(alpha[:1] if one_alpha else alpha)
    geometry = _BlockGeometry(
        sin_a=np.sin(a_rad),
        cos_a=np.cos(a_rad),
        frame_columns=None
        if frame is None
        else tuple(tuple(np.ascontiguousarray(axis[:, c]) for axis in frame) for c in range(3)),
        drop_radius_m=a0[:1] if np.all(a0 == a0[:1]) else a0,
    )
    out = _Outputs.empty(m, with_frame=frame is not None)
    # Blocks write their kept droplets back to back (a block never writes past its own
    # start), so droplets dropped into the surface cost no copy of the outputs.
    n_kept, resample, dropped = 0, int(max_resample), []
    if backend == "kernel":
        work = _KernelScratch(min(m, _BLOCK_DROPLETS), tables, geometry, frame, m)
        draw = _draw_block_kernel
    else:
        work = _Scratch(min(m, _BLOCK_DROPLETS))
        draw = _draw_block
    for start in range(0, m, _BLOCK_DROPLETS):
        stop = min(m, start + _BLOCK_DROPLETS)
        kept, dropped_events = draw(
            tables, geometry, event, sector[start:stop], start, stop, rng, out, n_kept, resample, work
        )
        n_kept += kept
        if dropped_events is not None:
            dropped.append(dropped_events)
    del sector
    n_dropped = m - n_kept
    event = event[:n_kept]
    out = out.head(n_kept)

    if backend == "kernel":
        droplet = work.droplet[:n_kept]  # written by the kernel's output pass
    else:
        # Droplet index within its event (event is non-decreasing by construction).
        per_event = counts.sum(axis=1)
        if dropped:
            per_event -= np.bincount(np.concatenate(dropped), minlength=n_ev)
        starts = np.cumsum(per_event) - per_event
        droplet = np.arange(n_kept, dtype=np.int64)
        droplet -= np.repeat(starts, per_event)
    return SplashSample(
        event=event,
        droplet=droplet,
        phi_deg=out.phi_deg,
        theta_deg=out.theta_deg,
        speed_m_s=out.speed_m_s,
        velocity_local_m_s=out.velocity_local_m_s,
        velocity_m_s=out.velocity_local_m_s if out.velocity_m_s is None else out.velocity_m_s,
        radius_m=out.radius_m,
        n_events=n_ev,
        n_dropped=n_dropped,
    )


#: Droplets per block of :func:`_draw_block`. Every intermediate lives in a preallocated
#: :class:`_Scratch` row of this length (256 KB in float64), so a block's working set stays
#: in the core's cache and no temporaries are allocated: on this VM a fresh 256 KB numpy
#: temporary cost more (page faults) than the arithmetic done on it.
_BLOCK_DROPLETS = 1 << 15

#: The largest float64 below 1 (where a droplet's position inside its sub-bin is clipped).
_ONE_BELOW = float(np.nextafter(1.0, 0.0))

#: Largest |exponent| of the float32 GEV transform ``expm1(-shape log y)``; beyond it (a
#: shape far outside the measured range) the block's elevations are computed in float64.
_FLOAT32_EXP_LIMIT = 80.0


@dataclass(frozen=True)
class _BinTables:
    """Per-(inclination, sub-bin) lookup tables of one sampler call, flattened.

    The surface tables are indexed by ``g = u * n_bins + s * k_sub + j`` for unique
    inclination u, sector s and sub-bin j of the sector; the sector CDFs by ``u * 18 + s``;
    the azimuth tables by ``b = s * k_sub + j``.
    """

    k_sub: int
    n_bins: int
    subbin_rad: float
    centre_rad: np.ndarray  # (n_bins,) azimuth of each sub-bin's centre
    inner_edges: tuple  # k_sub - 1 arrays (U * 18,): the sector's CDF at its inner sub-bin edges
    cdf_lo: np.ndarray  # (U * n_bins,) the sector's CDF at the sub-bin's lower edge
    inv_weight: np.ndarray  # (U * n_bins,) 1 / (the sub-bin's share of its sector); 0 if none
    mu_v: np.ndarray  # (U * n_bins,) surfaces at the sub-bin centres
    sigma_v: np.ndarray
    mu_theta: np.ndarray
    sigma_theta: np.ndarray
    shape_theta: np.ndarray
    shape_theta_f32: np.ndarray
    gumbel: bool  # some |shape_theta| is below _GUMBEL_EPS
    inv: np.ndarray | None  # (E,) unique-inclination index of each event; None for one

    @classmethod
    def build(cls, material, unique_alpha, inv, subbin_deg, k_sub):
        n_bins = N_SECTORS * k_sub
        bin_lo = -180.0 + subbin_deg * np.arange(n_bins)
        bin_centres = bin_lo + 0.5 * subbin_deg
        # A sector's droplets fall in its sub-bins in proportion to max(mu_N, 0) at the
        # sub-bin centres (uniformly when all are <= 0): each droplet's sub-bin is one
        # categorical draw, which over a sector's N droplets is the multinomial of docs/design.md §5.
        w = np.maximum(material.evaluate("mu_N", unique_alpha[:, None], bin_centres[None, :]), 0.0)
        w = w.reshape(unique_alpha.size, N_SECTORS, k_sub)
        w_sum = w.sum(axis=2, keepdims=True)
        w = np.where(w_sum > 0, w / np.where(w_sum > 0, w_sum, 1.0), 1.0 / k_sub)
        cdf = np.cumsum(w, axis=2)
        grid = _surfaces_on_grid(
            material, unique_alpha, bin_centres, ("mu_v", "sigma_v", "mu_theta", "sigma_theta", "shape_theta")
        )
        flat = {k: np.ascontiguousarray(v.reshape(-1)) for k, v in grid.items()}
        centre_rad = np.radians(bin_centres)
        with np.errstate(divide="ignore"):
            inv_weight = np.where(w > 0, 1.0 / w, 0.0).reshape(-1)
        return cls(
            k_sub=k_sub,
            n_bins=n_bins,
            subbin_rad=float(np.radians(subbin_deg)),
            centre_rad=centre_rad,
            inner_edges=tuple(np.ascontiguousarray(cdf[..., i].reshape(-1)) for i in range(k_sub - 1)),
            cdf_lo=np.ascontiguousarray((cdf - w).reshape(-1)),
            inv_weight=inv_weight,
            shape_theta_f32=flat["shape_theta"].astype(np.float32),
            gumbel=bool(np.any(np.abs(flat["shape_theta"]) < _GUMBEL_EPS)),
            inv=None if unique_alpha.size == 1 else inv,
            **flat,
        )


@dataclass(frozen=True)
class _BlockGeometry:
    """Per-event geometry of one sampler call; arrays of length 1 when shared by all events."""

    sin_a: np.ndarray  # (E,) or (1,) inclination
    cos_a: np.ndarray
    #: For output in the caller's frame: for each component c, the (E,) arrays
    #: ``(x_hat[:, c], y_hat[:, c], minus_d[:, c])``; None for local output.
    frame_columns: tuple | None
    drop_radius_m: np.ndarray  # (E,) or (1,) radius a0 of the impacting drop [m]

    def per_event(self, x, ev, out):
        """``x`` of each droplet of events ``ev`` (into ``out``), or its one value."""
        return x[0] if x.size == 1 else _gather(x, ev, out)


@dataclass
class _Outputs:
    """The sampler's per-droplet output arrays, filled block by block."""

    phi_deg: np.ndarray
    theta_deg: np.ndarray
    speed_m_s: np.ndarray
    velocity_local_m_s: np.ndarray
    velocity_m_s: np.ndarray | None
    radius_m: np.ndarray

    @classmethod
    def empty(cls, m, with_frame):
        return cls(
            phi_deg=np.empty(m),
            theta_deg=np.empty(m),
            speed_m_s=np.empty(m),
            velocity_local_m_s=np.empty((m, 3)),
            velocity_m_s=np.empty((m, 3)) if with_frame else None,
            radius_m=np.empty(m),
        )

    def head(self, n):
        """The first ``n`` droplets (views)."""
        return _Outputs(**{k: (None if v is None else v[:n]) for k, v in self.__dict__.items()})


class _Scratch:
    """Named scratch rows of :data:`_BLOCK_DROPLETS` elements, reused by every block of one
    sampler call; ``row(name, n)`` is a view of the first ``n`` elements."""

    _F64 = ("phi", "sin_p", "cos_p", "theta", "sin_t", "cos_t", "speed", "t0", "t1", "t2", "t3", "t4", "t5")
    _F32 = ("radial", "z_speed", "z_radius", "gev", "shape")
    _INDEX = ("q", "j", "b", "g", "sincos")

    def __init__(self, capacity: int):
        cap = max(1, int(capacity))
        self.uniforms = np.empty(4 * cap)
        self.mask = np.empty(cap, bool)
        self._rows = {k: np.empty(cap) for k in self._F64}
        self._rows.update({k: np.empty(cap, np.float32) for k in self._F32})
        self._rows.update({k: np.empty(cap, np.intp) for k in self._INDEX})

    def row(self, name: str, n: int) -> np.ndarray:
        return self._rows[name][:n]


def _draw_block(tables, geometry, event, sec, start, stop, rng, out, write_at, max_resample, work):
    """Droplets ``start:stop`` of one call (``event[start:stop]``, sectors ``sec``): sub-bin,
    azimuth, speed, elevation, direction and radius of each. The droplets that still point
    into the surface after ``max_resample`` redraws are dropped; the others are written to
    ``out`` and ``event`` from ``write_at`` on (``write_at <= start``). Returns their number.

    Each droplet uses four uniforms:

    - ``u0`` picks its sub-bin by the inverse of the sector's sub-bin CDF; where it falls
      inside that sub-bin's share of the CDF is itself uniform and independent of the
      choice, and places the azimuth inside the sub-bin (inversion of the piecewise-uniform
      azimuth law of the sector);
    - ``u1, u2`` give a Box-Muller pair of independent standard normals (speed, log-radius);
    - ``u3`` gives the GEV elevation by inversion.

    Precision: the uniforms are float64 (53 bits). The transforms that only shape a
    variate's law (Box-Muller, the GEV quantile after ``-log u``) run in float32, which
    numpy vectorises about 10x faster here; their relative error (~1e-7) is far below what
    any sample can resolve. Everything that ties outputs together (the sines and cosines of
    the returned angles, the velocities) is float64, so ``velocity`` agrees with
    ``(phi, theta, speed)`` to float64 rounding.
    """
    t, ev, w = tables, event[start:stop], work
    n = ev.size
    row = w.row
    u = rng.random(out=w.uniforms[: 4 * n]).reshape(4, n)
    t0, t1, t2, t3, t4 = (row(k, n) for k in ("t0", "t1", "t2", "t3", "t4"))
    mask = w.mask[:n]

    # Sub-bin b (sector-major) and its surface-table row g.
    if t.inv is None:
        q = sec
    else:
        q = _gather(t.inv, ev, row("q", n))
        q *= N_SECTORS
        q += sec
    j = row("j", n)
    j[...] = 0
    for edges in t.inner_edges:
        np.greater_equal(u[0], _gather(edges, q, t0), out=mask)
        j += mask
    b = np.multiply(sec, t.k_sub, out=row("b", n))
    b += j
    if t.inv is None:
        g = b
    else:
        g = _gather(t.inv, ev, row("g", n))
        g *= t.n_bins
        g += b

    # Azimuth: phi = centre + dphi (r - 1/2), r = where u0 falls inside the sub-bin's share
    # of the sector CDF (uniform on [0, 1), independent of the sub-bin chosen).
    r = np.subtract(u[0], _gather(t.cdf_lo, g, t0), out=t0)
    r *= _gather(t.inv_weight, g, t1)
    np.minimum(r, _ONE_BELOW, out=r)
    r -= 0.5
    r *= t.subbin_rad
    phi_r = np.add(_gather(t.centre_rad, b, row("phi", n)), r, out=row("phi", n))
    sin_p, cos_p = _sincos(
        phi_r, out=(row("sin_p", n), row("cos_p", n)), tmp=(t0, t1, t2, t3, t4), idx=row("sincos", n)
    )

    # Speed and log-radius: one Box-Muller pair (float32 transform of float64 uniforms;
    # 1 - u1 lies in (0, 1], so its log is finite).
    radial = row("radial", n)
    radial[...] = np.subtract(1.0, u[1], out=t0)
    np.log(radial, out=radial)
    radial *= -2.0
    np.sqrt(radial, out=radial)
    z_speed, z_radius = row("z_speed", n), row("z_radius", n)
    z_speed[...] = np.multiply(u[2], 2.0 * np.pi, out=t0)
    np.sin(z_speed, out=z_radius)
    np.cos(z_speed, out=z_speed)
    z_speed *= radial
    z_radius *= radial
    speed_mm_s = _gather(t.mu_v, g, row("speed", n))
    speed_mm_s += np.multiply(_gather(t.sigma_v, g, t0), z_speed, out=t0)
    _redraw_nonpositive(speed_mm_s, lambda i: (t.mu_v[g[i]], t.sigma_v[g[i]]), rng)

    # Elevation: GEV by inversion, theta = loc + scale z, z = expm1(-shape log y) / shape,
    # y = -log u3 ~ Exp(1) (float64), the rest in float32 unless it could overflow.
    theta = row("theta", n)
    y = np.maximum(u[3], np.finfo(float).tiny, out=t0)
    np.log(y, out=y)
    np.negative(y, out=y)
    z = row("gev", n)
    z[...] = y
    np.log(z, out=z)
    shape32 = _gather(t.shape_theta_f32, g, row("shape", n))
    z *= shape32
    np.negative(z, out=z)
    if t.gumbel or max(z.max(initial=0.0), -z.min(initial=0.0)) > _FLOAT32_EXP_LIMIT:
        gev_params = (np.take(t.mu_theta, g), np.take(t.sigma_theta, g), np.take(t.shape_theta, g))
        theta[...] = _gev_from_uniform(u[3], *gev_params, t.gumbel)
    else:
        np.expm1(z, out=z)
        z /= shape32
        _gather(t.mu_theta, g, theta)
        theta += np.multiply(_gather(t.sigma_theta, g, t0), z, out=t0)
    theta_rad = np.multiply(theta, np.pi / 180.0, out=row("t5", n))
    sin_t, cos_t = _sincos(
        theta_rad, out=(row("sin_t", n), row("cos_t", n)), tmp=(t0, t1, t2, t3, t4), idx=row("sincos", n)
    )

    # Directions into the surface: redraw phi (within its sub-bin) and theta, then drop.
    # n = sin(a) x_hat + cos(a) (-d) in the local frame, so dir . n =
    # sin(a) cos(th) cos(ph) + cos(a) sin(th).
    sin_a = geometry.per_event(geometry.sin_a, ev, out=t1)
    cos_a = geometry.per_event(geometry.cos_a, ev, out=t2)
    test = np.multiply(cos_t, cos_p, out=t0)
    test *= sin_a
    test += np.multiply(sin_t, cos_a, out=t3)
    bad = np.flatnonzero(np.less_equal(test, 0.0, out=mask))
    if bad.size and max_resample:
        bad = _redraw_into_surface(
            bad,
            t,
            b[bad],
            g[bad],
            sin_a if np.ndim(sin_a) == 0 else sin_a[bad],
            cos_a if np.ndim(cos_a) == 0 else cos_a[bad],
            rng,
            max_resample,
            phi_r,
            theta,
            sin_p,
            cos_p,
            sin_t,
            cos_t,
        )

    dropped_events = ev[bad] if bad.size else None
    if bad.size:
        keep = np.ones(n, bool)
        keep[bad] = False
        idx = np.flatnonzero(keep)
        ev, phi_r, theta, speed_mm_s, z_radius, cos_p, sin_p, cos_t, sin_t = (
            x[idx] for x in (ev, phi_r, theta, speed_mm_s, z_radius, cos_p, sin_p, cos_t, sin_t)
        )
        n = idx.size
        t0, t1, t2, t3 = (x[:n] for x in (t0, t1, t2, t3))
    sl = slice(write_at, write_at + n)
    if write_at != start or bad.size:
        event[sl] = ev
    phi_deg = np.degrees(phi_r, out=out.phi_deg[sl])
    phi_deg[phi_deg <= -180.0] += 360.0  # (-180, 180]
    out.theta_deg[sl] = theta
    speed_m_s = np.multiply(speed_mm_s, 1.0e-3, out=out.speed_m_s[sl])
    vl = out.velocity_local_m_s[sl]
    horiz = np.multiply(speed_m_s, cos_t, out=t0)
    np.multiply(horiz, cos_p, out=vl[:, 0])
    np.multiply(horiz, sin_p, out=vl[:, 1])
    np.multiply(speed_m_s, sin_t, out=vl[:, 2])
    if geometry.frame_columns is not None:
        vw = out.velocity_m_s[sl]
        for c, axes in enumerate(geometry.frame_columns):
            acc = np.multiply(vl[:, 0], _gather(axes[0], ev, t1), out=t2)
            acc += np.multiply(vl[:, 1], _gather(axes[1], ev, t1), out=t3)
            acc += np.multiply(vl[:, 2], _gather(axes[2], ev, t1), out=t3)
            vw[:, c] = acc
    a0 = geometry.per_event(geometry.drop_radius_m, ev, out=t1)
    _lognormal_radii(z_radius, a0, out=out.radius_m[sl])
    return n, dropped_events


def _redraw_into_surface(bad, t, bb, gb, sa, ca, rng, max_resample, phi_r, theta, sin_p, cos_p, sin_t, cos_t):
    """Redraw the azimuth (inside its sub-bin) and elevation of the droplets ``bad`` of a
    block, whose direction points into the surface, up to ``max_resample`` times; write the
    first draw that leaves the surface into ``phi_r, theta`` and their sines and cosines.
    ``bb, gb`` are their sub-bins and table rows, ``sa, ca`` the sine and cosine of their
    inclination (arrays over ``bad``, or scalars when shared).
    Returns the indices still pointing into the surface (to be dropped).

    All ``max_resample`` candidates of a droplet are drawn at once and the first one that
    leaves the surface is kept: the same law as redrawing one at a time until success.
    """
    k, r = bad.size, int(max_resample)
    p_new = t.centre_rad[bb] + t.subbin_rad * (rng.random((r, k)) - 0.5)
    t_new = _gev_from_uniform(
        rng.random((r, k)), t.mu_theta[gb], t.sigma_theta[gb], t.shape_theta[gb], t.gumbel
    )
    sp, cp = (x.reshape(r, k) for x in _sincos(p_new.reshape(-1)))
    st, ct = (x.reshape(r, k) for x in _sincos(np.radians(t_new).reshape(-1)))
    ok = sa * ct * cp + ca * st > 0
    first = ok.argmax(axis=0)
    col = np.arange(k)
    found = ok[first, col]
    at, first, col = bad[found], first[found], col[found]
    phi_r[at], theta[at] = p_new[first, col], t_new[first, col]
    sin_p[at], cos_p[at], sin_t[at], cos_t[at] = (
        sp[first, col],
        cp[first, col],
        st[first, col],
        ct[first, col],
    )
    return bad[~found]


#: The sampler's implementations: the compiled kernels and the numpy reference.
SAMPLER_BACKENDS = ("kernel", "numpy")


class _KernelScratch:
    """Per-call arguments and scratch rows of :func:`_draw_block_kernel` (capacity droplets)."""

    def __init__(self, capacity: int, tables, geometry, frame, n_droplets: int):
        from . import _sampler_kernels

        self.kernels = _sampler_kernels
        #: The output ``droplet`` (index within its event) and the output pass's running
        #: (event, next index) across blocks.
        self.droplet = np.empty(n_droplets, np.int64)
        self.droplet_state = np.array([-1, 0], np.int64)
        cap = max(1, int(capacity))
        self.uniforms = np.empty(4 * cap)
        self.g = np.empty(cap, np.int64)
        self.b = np.empty(cap, np.int64)
        self.into = np.empty(cap, bool)
        self.rows = {
            k: np.empty(cap)
            for k in ("phi", "sin_p", "cos_p", "speed", "z_radius", "theta", "sin_t", "cos_t")
        }
        t = tables
        self.inv = np.empty(0, np.int64) if t.inv is None else np.ascontiguousarray(t.inv, np.int64)
        n_q = t.cdf_lo.size // t.k_sub
        self.inner_edges = np.stack(t.inner_edges) if t.inner_edges else np.empty((0, n_q))
        self.frame = (
            np.empty((0, 0, 0))
            if frame is None
            else np.ascontiguousarray(np.stack([np.stack(axes) for axes in geometry.frame_columns]))
        )
        self.sin_a = np.ascontiguousarray(geometry.sin_a, float)
        self.cos_a = np.ascontiguousarray(geometry.cos_a, float)
        self.drop_radius_m = np.ascontiguousarray(geometry.drop_radius_m, float)


def _draw_block_kernel(tables, geometry, event, sec, start, stop, rng, out, write_at, max_resample, work):
    """:func:`_draw_block` through the compiled kernels (same arguments, same result laws,
    same uniforms: the block's ``4 n`` uniforms first, then the reference's redraws)."""
    t, w, k = tables, work, work.kernels
    ev = event[start:stop]
    n = ev.size
    u = rng.random(out=w.uniforms[: 4 * n]).reshape(4, n)
    rows = {name: v[:n] for name, v in w.rows.items()}
    g, b, into = w.g[:n], w.b[:n], w.into[:n]
    phi, sin_p, cos_p, theta, sin_t, cos_t = (
        rows[x] for x in ("phi", "sin_p", "cos_p", "theta", "sin_t", "cos_t")
    )
    speed = rows["speed"]
    n_nonpositive, n_into = k.draw_droplets(
        u,
        ev,
        sec,
        w.inv,
        w.inner_edges,
        t.cdf_lo,
        t.inv_weight,
        t.centre_rad,
        t.mu_v,
        t.sigma_v,
        t.mu_theta,
        t.sigma_theta,
        t.shape_theta,
        t.k_sub,
        t.n_bins,
        N_SECTORS,
        t.subbin_rad,
        w.sin_a,
        w.cos_a,
        _SINCOS_TABLE[0],
        _SINCOS_TABLE[1],
        g,
        b,
        phi,
        sin_p,
        cos_p,
        speed,
        rows["z_radius"],
        theta,
        sin_t,
        cos_t,
        into,
    )
    if n_nonpositive:
        _redraw_nonpositive(speed, lambda i: (t.mu_v[g[i]], t.sigma_v[g[i]]), rng)
    dropped_events = None
    if n_into:
        bad = np.flatnonzero(into)
        if max_resample:
            # The reference's uniforms in its order (_redraw_into_surface), one compiled loop.
            shape = (int(max_resample), bad.size)
            phi_u, theta_u = rng.random(shape), rng.random(shape)
            left = k.redraw_into_surface(
                bad,
                phi_u,
                theta_u,
                ev,
                b,
                g,
                t.centre_rad,
                t.subbin_rad,
                t.mu_theta,
                t.sigma_theta,
                t.shape_theta,
                w.sin_a,
                w.cos_a,
                _SINCOS_TABLE[0],
                _SINCOS_TABLE[1],
                phi,
                theta,
                sin_p,
                cos_p,
                sin_t,
                cos_t,
                into,
            )
            bad = bad[into[bad]] if left else bad[:0]
        if bad.size:
            dropped_events = ev[bad].copy()  # before write_droplets compacts event in place
    kept = k.write_droplets(
        ev,
        into,
        phi,
        theta,
        speed,
        rows["z_radius"],
        sin_p,
        cos_p,
        sin_t,
        cos_t,
        w.frame,
        w.drop_radius_m,
        write_at,
        w.droplet_state,
        event,
        w.droplet,
        out.phi_deg,
        out.theta_deg,
        out.speed_m_s,
        out.velocity_local_m_s,
        out.velocity_local_m_s if out.velocity_m_s is None else out.velocity_m_s,
        out.radius_m,
    )
    return int(kept), dropped_events


def benchmark_sampler(
    material: SplashMaterial | str = "wood",
    alpha_deg: float = 30.0,
    n_events: int = 100_000,
    seed: int = 0,
    chunk_events: int | None = 10_000,
    repeats: int = 1,
    backend: str = "kernel",
) -> float:
    """Throughput of :func:`sample_splashes` in impacts per second (one process, one core).

    Cost is proportional to the droplets made, so a 100,000-impact run of a rough material
    (wood: ~410 droplets per splash at 30°, 41 M droplets) takes far longer than a smooth
    one (plastic: ~62 per splash).

    Parameters
    ----------
    material : SplashMaterial or str
        Material or preset name.
    alpha_deg : float
        Inclination of every impact [deg].
    n_events : int
        Impacts to sample in total.
    seed : int
        Seed of the Generator.
    chunk_events : int or None
        Sample in chunks of this many impacts (bounds memory: ~100 bytes per droplet);
        None samples all at once.
    repeats : int
        Run this many times and report the fastest (less sensitive to a busy machine).
    backend : {"kernel", "numpy"}
        See :func:`sample_splashes`. The kernels are compiled (or read from the cache) by a
        warm-up call (up to 1,000 impacts) before the clock starts: compile time is the first-frame latency's.

    Returns
    -------
    float
        Impacts per second (wall clock, including building the output arrays).
    """
    from .model import load_material

    mat = load_material(material) if isinstance(material, str) else material
    chunk = int(chunk_events or n_events)
    # Warm-up: the kernels compile lazily, the into-surface redraw only when a droplet needs
    # one, which one impact may not have: up to 1,000 impacts (tens of thousands of droplets)
    # compile every path.
    sample_splashes(
        mat, alpha_deg, np.random.default_rng(seed), n_events=min(int(n_events), 1000), backend=backend
    )
    best = np.inf
    for r in range(max(1, int(repeats))):
        rng = np.random.default_rng(seed + r)
        t0 = time.perf_counter()
        done = 0
        while done < n_events:
            n = min(chunk, n_events - done)
            sample_splashes(mat, alpha_deg, rng, n_events=n, backend=backend)
            done += n
        best = min(best, time.perf_counter() - t0)
    return n_events / best


def benchmark_uniforms(n_droplets: int, seed: int = 0) -> float:
    """Seconds to draw 4 uniforms per droplet for ``n_droplets`` droplets, in the sampler's
    blocks (:data:`_BLOCK_DROPLETS`) into one reused buffer: the floor under any sampler that
    takes its randomness from a numpy Generator, the baseline of the benchmark's sampler line."""
    rng = np.random.default_rng(seed)
    buf = np.empty(4 * _BLOCK_DROPLETS)
    t0 = time.perf_counter()
    for start in range(0, int(n_droplets), _BLOCK_DROPLETS):
        n = min(_BLOCK_DROPLETS, int(n_droplets) - start)
        rng.random(out=buf[: 4 * n])
    return time.perf_counter() - t0


# ---------------------------------------------------------------------- analytic laws
# The distributions the sampler draws from, for one 20° sector of one half of the splash
# (|phi| in [phi_lo, phi_lo + 20)), *after* the into-surface resampling. A kept droplet's
# (phi, theta) is the first draw inside the acceptance region A = {dir . n > 0}, so within a
# sub-bin it is uniform x GEV restricted to A; a sub-bin keeps a fraction
# 1 - (1 - P(A))^(1 + max_resample) of its droplets. These are what the plots draw as model
# curves and what the goodness-of-fit tests compare samples against.
def gev_cdf(x, loc, scale, shape):
    """GEV CDF of EGSR07 eq. 4 (scipy ``genextreme.cdf(x, -shape, loc, scale)``), vectorised.

    ``F = exp(-(1 + shape z)^(-1/shape))`` with ``z = (x - loc)/scale``; 0 / 1 outside the
    support; the Gumbel limit ``exp(-exp(-z))`` for shape -> 0.
    """
    z = (np.asarray(x, float) - loc) / scale
    shape = np.asarray(shape, float)
    small = np.abs(shape) < _GUMBEL_EPS
    safe = np.where(small, 1.0, shape)
    t = 1.0 + safe * z
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        general = np.exp(-np.power(np.maximum(t, 0.0), -1.0 / safe))
        general = np.where(t > 0, general, np.where(safe > 0, 0.0, 1.0))
        gumbel = np.exp(-np.exp(-z))
    return np.where(small, gumbel, general)


def gev_pdf(x, loc, scale, shape):
    """GEV density matching :func:`gev_cdf` [1/unit of x]."""
    z = (np.asarray(x, float) - loc) / scale
    shape = np.asarray(shape, float)
    small = np.abs(shape) < _GUMBEL_EPS
    safe = np.where(small, 1.0, shape)
    t = 1.0 + safe * z
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tp = np.power(np.maximum(t, 1e-300), -1.0 / safe)
        general = np.where(t > 0, tp * np.exp(-tp) / np.maximum(t, 1e-300), 0.0) / scale
        gumbel = np.exp(-z - np.exp(-z)) / scale
    return np.where(small, gumbel, general)


def _sector_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample, n_phi):
    k = _subbins_per_sector(subbin_deg)
    a = float(np.clip(alpha_deg, 0.0, SPLASH_MAX_MEASURED_INCLINATION_DEG))
    sin_a, cos_a = np.sin(np.radians(alpha_deg)), np.cos(np.radians(alpha_deg))
    centres = phi_lo_deg + subbin_deg * (np.arange(k) + 0.5)
    w = np.maximum(material.evaluate("mu_N", a, centres), 0.0)
    w = w / w.sum() if w.sum() > 0 else np.full(k, 1.0 / k)
    loc = material.evaluate("mu_theta", a, centres)
    scale = material.evaluate("sigma_theta", a, centres)
    c = -material.evaluate("shape_theta", a, centres)
    # Fine phi grid inside each sub-bin (midpoints): (K, n_phi).
    phi = phi_lo_deg + subbin_deg * (np.arange(k)[:, None] + (np.arange(n_phi) + 0.5) / n_phi)
    # dir . n = sin(a) cos(ph) cos(th) + cos(a) sin(th) = R sin(th + beta): accept th in
    # (-beta, 180 - beta) (GEV mass beyond one turn is negligible for elevation laws).
    beta = np.degrees(np.arctan2(sin_a * np.cos(np.radians(phi)), cos_a))
    lo, hi = -beta, 180.0 - beta
    xi = -c
    p_acc_phi = gev_cdf(hi, loc[:, None], scale[:, None], xi[:, None]) - gev_cdf(
        lo, loc[:, None], scale[:, None], xi[:, None]
    )  # (K, n_phi) P(accept | phi)
    p_acc = p_acc_phi.mean(axis=1)
    p_keep = 1.0 - (1.0 - p_acc) ** (1 + int(max_resample))
    wk = w * p_keep
    wk = wk / wk.sum() if wk.sum() > 0 else w
    return dict(
        centres=centres,
        weights=wk,
        loc=loc,
        scale=scale,
        c=c,
        lo=lo,
        hi=hi,
        p_acc=p_acc,
        p_acc_phi=p_acc_phi,
        phi=phi,
        p_keep=p_keep,
        alpha_eval=a,
    )


def sector_theta_cdf(
    material, alpha_deg, phi_lo_deg, theta_deg, *, subbin_deg=SPLASH_SUBBIN_DEG, max_resample=4, n_phi=32
):
    """CDF of the elevation of kept droplets in the sector ``|phi| in [lo, lo + 20)``.

    Parameters
    ----------
    material : SplashMaterial
    alpha_deg : float
        Inclination [deg].
    phi_lo_deg : float
        Lower edge of the 20° sector in [0, 160], a multiple of 20.
    theta_deg : array_like
        Where to evaluate [deg].

    Returns
    -------
    ndarray
        Same shape as ``theta_deg``.
    """
    mix = _sector_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample, n_phi)
    x = np.asarray(theta_deg, float)
    flat = x.reshape(-1)[:, None, None]
    c, loc, scale = (mix[k][None, :, None] for k in ("c", "loc", "scale"))
    lo, hi = mix["lo"][None], mix["hi"][None]
    inside = gev_cdf(np.clip(flat, lo, hi), loc, scale, -c) - gev_cdf(lo, loc, scale, -c)
    per_bin = inside.mean(axis=2) / np.maximum(mix["p_acc"], 1e-300)[None, :]
    return (per_bin @ mix["weights"]).reshape(x.shape)


def sector_phi_cdf(
    material, alpha_deg, phi_lo_deg, phi_deg, *, subbin_deg=SPLASH_SUBBIN_DEG, max_resample=4, n_phi=32
):
    """CDF of ``|phi|`` of kept droplets inside the sector ``[lo, lo + 20)`` [deg].

    Piecewise over the sub-bins (weights ``mu_N`` at their centres times the kept
    fraction); inside a sub-bin the density is proportional to the acceptance
    probability P(dir . n > 0 | phi) (uniform at alpha = 0).
    """
    mix = _sector_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample, n_phi)
    x = np.asarray(phi_deg, float)
    cell = subbin_deg / n_phi
    cell_lo = mix["phi"] - 0.5 * cell  # (K, n_phi)
    pa = mix["p_acc_phi"]
    frac = np.clip((x.reshape(-1)[:, None, None] - cell_lo[None]) / cell, 0.0, 1.0)
    per_bin = (frac * pa[None]).sum(axis=2) / np.maximum(pa.sum(axis=1), 1e-300)[None]
    return (per_bin @ mix["weights"]).reshape(x.shape)


def sector_theta_pdf(
    material, alpha_deg, phi_lo_deg, theta_deg, *, subbin_deg=SPLASH_SUBBIN_DEG, max_resample=4, n_phi=32
):
    """Density [1/deg] matching :func:`sector_theta_cdf`."""
    mix = _sector_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample, n_phi)
    x = np.asarray(theta_deg, float)
    flat = x.reshape(-1)[:, None, None]
    c, loc, scale = (mix[k][None, :, None] for k in ("c", "loc", "scale"))
    lo, hi = mix["lo"][None], mix["hi"][None]
    dens = gev_pdf(flat, loc, scale, -c) * ((flat > lo) & (flat < hi))
    per_bin = dens.mean(axis=2) / np.maximum(mix["p_acc"], 1e-300)[None, :]
    return (per_bin @ mix["weights"]).reshape(x.shape)


def _speed_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample):
    mix = _sector_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample, 8)
    a, centres = mix["alpha_eval"], mix["centres"]
    return mix["weights"], material.evaluate("mu_v", a, centres), material.evaluate("sigma_v", a, centres)


def sector_speed_cdf(
    material, alpha_deg, phi_lo_deg, speed_m_s, *, subbin_deg=SPLASH_SUBBIN_DEG, max_resample=4
):
    """CDF of kept droplets' speed [m/s] in a 20° sector: mixture of truncated Gaussians."""
    w, mu, sd = _speed_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample)
    v = np.asarray(speed_m_s, float).reshape(-1)[:, None] * 1e3
    p0 = stats.norm.cdf(0.0, mu, sd)
    cdf = np.clip((stats.norm.cdf(v, mu, sd) - p0) / (1.0 - p0), 0.0, 1.0)
    return (cdf @ w).reshape(np.shape(speed_m_s))


def sector_speed_pdf(
    material, alpha_deg, phi_lo_deg, speed_m_s, *, subbin_deg=SPLASH_SUBBIN_DEG, max_resample=4
):
    """Density [1/(m/s)] matching :func:`sector_speed_cdf`."""
    w, mu, sd = _speed_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample)
    v = np.asarray(speed_m_s, float).reshape(-1)[:, None] * 1e3
    pdf = stats.norm.pdf(v, mu, sd) / stats.norm.sf(0.0, mu, sd) * (v > 0) * 1e3
    return (pdf @ w).reshape(np.shape(speed_m_s))


def sector_count_pmf(material, alpha_deg, phi_deg, k) -> np.ndarray:
    """P(N = k) of one sector's drawn count, ``round(Gaussian)`` clipped at 0 (before drops).

    Parameters
    ----------
    material : SplashMaterial
    alpha_deg : float
        Inclination [deg] (no fade or speed scaling applied).
    phi_deg : float
        Sector centre [deg].
    k : array_like of int
        Counts >= 0.
    """
    a = float(np.clip(alpha_deg, 0.0, SPLASH_MAX_MEASURED_INCLINATION_DEG))
    mu = float(material.evaluate("mu_N", a, phi_deg))
    sd = float(material.evaluate("sigma_N", a, phi_deg))
    k = np.asarray(k, float)
    upper = stats.norm.cdf(k + 0.5, mu, sd)
    lower = np.where(k <= 0, 0.0, stats.norm.cdf(k - 0.5, mu, sd))
    return upper - lower
