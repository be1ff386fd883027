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

Randomness: the counts come from ``rng`` directly; then one 64-bit key is drawn from it and
every droplet's uniforms are words of a counter-based generator keyed by it and indexed by
the droplet's number in the call (:mod:`._stream`), so a droplet is a pure function of (key,
index) whatever order or backend draws it. The outputs are carved from recycled memory
(:mod:`compositor._buffers`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import special

from .. import _buffers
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
from . import _stream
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
    return material.evaluate_many(keys, a, p)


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
        ``"kernel"``: the compiled per-droplet pass (:mod:`._sampler_kernels`, numba);
        ``"numpy"``: the vectorised numpy reference. Both derive every droplet's uniforms,
        redraws included, from the same counter-based stream (:mod:`._stream`), so they give
        the same droplets from one ``rng``, to ~1e-9 relative (the kernel's law-precision
        inline log and exp, its sine and cosine, against numpy's).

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

    # 2.-4. Per droplet. Every droplet's uniforms come from one key drawn here, by counter
    # (._stream): both backends derive the same uniforms from it.
    key = _stream.draw_key(rng)
    tables = _BinTables.build(material, unique_alpha, inv, subbin_deg, k_sub)
    m = int(counts.sum())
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
    out, event, droplet = _Outputs.empty(m, with_frame=frame is not None)
    if backend == "kernel":
        n_kept = _sample_with_kernel(counts, key, tables, geometry, int(max_resample), out, event, droplet)
        droplet = droplet[:n_kept]
    else:
        n_kept, droplet = _sample_with_numpy(counts, key, tables, geometry, int(max_resample), out, event)
    n_dropped = m - n_kept
    event = event[:n_kept]
    out = out.head(n_kept)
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


#: Droplets per block of the numpy reference (:func:`_draw_block`): its intermediates are a
#: few arrays of this length (256 KB each in float64), so a block's working set stays in the
#: core's cache.
_BLOCK_DROPLETS = 1 << 15

#: The largest float64 below 1 (where a droplet's position inside its sub-bin is clipped).
_ONE_BELOW = float(np.nextafter(1.0, 0.0))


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
        """The outputs of ``m`` droplets and their ``event`` and ``droplet`` columns (int64),
        from one recycled block (:mod:`compositor._buffers`: no page faults in steady state)."""
        specs = [("event", np.int64, 0), ("droplet", np.int64, 0)]
        specs += [(k, np.float64, 0) for k in ("phi_deg", "theta_deg", "speed_m_s", "radius_m")]
        specs += [("velocity_local_m_s", np.float64, 3)]
        if with_frame:
            specs += [("velocity_m_s", np.float64, 3)]
        c = _buffers.columns(m, specs)
        out = cls(
            phi_deg=c["phi_deg"],
            theta_deg=c["theta_deg"],
            speed_m_s=c["speed_m_s"],
            velocity_local_m_s=c["velocity_local_m_s"],
            velocity_m_s=c.get("velocity_m_s"),
            radius_m=c["radius_m"],
        )
        return out, c["event"], c["droplet"]

    def head(self, n):
        """The first ``n`` droplets (views)."""
        return _Outputs(**{k: (None if v is None else v[:n]) for k, v in self.__dict__.items()})


#: The sampler's implementations: the compiled kernel and the numpy reference.
SAMPLER_BACKENDS = ("kernel", "numpy")


def _stream_keys(key: int) -> tuple[int, int, int]:
    """The call's three stream keys: droplets, into-surface redraws, speed redraws."""
    return key, _stream.redraw_key(key), _stream.speed_key(key)


def _sample_with_kernel(counts, key, tables, geometry, max_resample, out, event, droplet) -> int:
    """Every droplet through :func:`._sampler_kernels.sample_droplets`; returns how many
    were kept (written to the head of ``out``, ``event`` and ``droplet``)."""
    from . import _sampler_kernels  # numba: loaded (compiled or read from its cache) on first use

    t, g = tables, geometry
    n_q = t.cdf_lo.size // t.k_sub
    frame = (
        np.empty((0, 0, 0))
        if g.frame_columns is None
        else np.ascontiguousarray(np.stack([np.stack(axes) for axes in g.frame_columns]))
    )
    k0, k1, k2 = (np.uint64(k) for k in _stream_keys(key))
    return int(
        _sampler_kernels.sample_droplets(
            np.ascontiguousarray(counts, np.int64),
            k0,
            k1,
            k2,
            np.empty(0, np.int64) if t.inv is None else np.ascontiguousarray(t.inv, np.int64),
            np.stack(t.inner_edges) if t.inner_edges else np.empty((0, n_q)),
            t.cdf_lo,
            t.inv_weight,
            t.centre_rad,
            t.mu_v,
            t.sigma_v,
            t.mu_theta,
            t.sigma_theta,
            t.shape_theta,
            np.where(
                np.abs(t.shape_theta) < _GUMBEL_EPS,
                1.0,
                1.0 / np.where(t.shape_theta == 0, 1.0, t.shape_theta),
            ),
            t.k_sub,
            t.subbin_rad,
            np.ascontiguousarray(g.sin_a, float),
            np.ascontiguousarray(g.cos_a, float),
            frame,
            np.ascontiguousarray(g.drop_radius_m, float),
            max_resample,
            event,
            droplet,
            out.phi_deg,
            out.theta_deg,
            out.speed_m_s,
            out.velocity_local_m_s,
            out.velocity_local_m_s if out.velocity_m_s is None else out.velocity_m_s,
            out.radius_m,
        )
    )


def _sample_with_numpy(counts, key, tables, geometry, max_resample, out, event):
    """Every droplet through the numpy reference, block by block; returns the number kept
    and their index within their impact."""
    n_ev = counts.shape[0]
    m = event.size
    event[:] = np.repeat(np.arange(n_ev, dtype=np.int64), counts.sum(axis=1))
    sector = np.repeat(np.tile(np.arange(N_SECTORS, dtype=np.intp), n_ev), counts.reshape(-1))
    keys = _stream_keys(key)
    # Blocks write their kept droplets back to back (a block never writes past its own
    # start), so droplets dropped into the surface cost no copy of the outputs.
    n_kept, dropped = 0, []
    for start in range(0, m, _BLOCK_DROPLETS):
        stop = min(m, start + _BLOCK_DROPLETS)
        kept, dropped_events = _draw_block(
            tables, geometry, event, sector[start:stop], start, stop, keys, out, n_kept, max_resample
        )
        n_kept += kept
        if dropped_events is not None:
            dropped.append(dropped_events)
    # Droplet index within its event (event is non-decreasing by construction).
    per_event = counts.sum(axis=1)
    if dropped:
        per_event -= np.bincount(np.concatenate(dropped), minlength=n_ev)
    starts = np.cumsum(per_event) - per_event
    droplet = np.arange(n_kept, dtype=np.int64)
    droplet -= np.repeat(starts, per_event)
    return n_kept, droplet


def _positive_normal_from_uniform(u, mean, std) -> np.ndarray:
    """Gaussian(mean, std) truncated to > 0 at the uniforms ``u`` (upper-tail inversion, as
    :func:`_redraw_nonpositive`'s last step); at least ``tiny``."""
    tiny = np.finfo(float).tiny
    q = np.maximum(u * special.ndtr(mean / std), tiny)
    return np.maximum(mean - std * special.ndtri(q), tiny)


def _draw_block(tables, geometry, event, sec, start, stop, keys, out, write_at, max_resample):
    """Droplets ``start:stop`` of one call (``event[start:stop]``, sectors ``sec``): sub-bin,
    azimuth, speed, elevation, direction and radius of each. The droplets that still point
    into the surface after ``max_resample`` redraws are dropped; the others are written to
    ``out`` and ``event`` from ``write_at`` on (``write_at <= start``). Returns their number
    and the events of the dropped ones (or None).

    Droplet ``i`` of the call takes four uniforms, words ``2 i`` and ``2 i + 1`` of the call's
    stream (:mod:`._stream`; ``keys``: the droplet, redraw and speed stream keys):

    - ``u0`` picks its sub-bin by the inverse of the sector's sub-bin CDF; where it falls
      inside that sub-bin's share of the CDF is itself uniform and independent of the
      choice, and places the azimuth inside the sub-bin (inversion of the piecewise-uniform
      azimuth law of the sector);
    - ``u1, u2`` give a Box-Muller pair of independent standard normals (speed, log-radius);
      a speed <= 0 is replaced by a draw from the law truncated to > 0, by inversion at the
      uniform of word ``i`` of the speed stream (a rejection step: the same law);
    - ``u3`` gives the GEV elevation by inversion.

    Plain float64 numpy: this is the reference of the compiled kernel.
    """
    t, ev = tables, event[start:stop]
    n = ev.size
    key, key_redraw, key_speed = keys
    i = np.arange(start, stop, dtype=np.uint64)
    w0 = _stream.words(key, 2 * i)
    w1 = _stream.words(key, 2 * i + 1)
    u0, u2 = _stream.high_uniform(w0), _stream.low_uniform(w0)
    u1, u3 = _stream.high_uniform(w1), _stream.low_uniform(w1)
    del w0, w1

    # Sub-bin b (sector-major) and its surface-table row g.
    q = sec if t.inv is None else t.inv[ev] * N_SECTORS + sec
    j = np.zeros(n, np.intp)
    for edges in t.inner_edges:
        j += u0 >= edges[q]
    b = sec * t.k_sub + j
    g = b if t.inv is None else t.inv[ev] * t.n_bins + b

    # Azimuth: phi = centre + dphi (r - 1/2), r = where u0 falls inside the sub-bin's share
    # of the sector CDF (uniform on [0, 1), independent of the sub-bin chosen).
    r = np.minimum((u0 - t.cdf_lo[g]) * t.inv_weight[g], _ONE_BELOW)
    phi_r = t.centre_rad[b] + (r - 0.5) * t.subbin_rad

    # Speed and log-radius: one Box-Muller pair (u1 lies in (0, 1): its log is finite).
    radial = np.sqrt(-2.0 * np.log(u1))
    angle = 2.0 * np.pi * u2
    z_radius = radial * np.sin(angle)
    speed_mm_s = t.mu_v[g] + t.sigma_v[g] * (radial * np.cos(angle))
    bad_speed = np.flatnonzero(speed_mm_s <= 0)
    if bad_speed.size:
        u = _stream.high_uniform(_stream.words(key_speed, i[bad_speed]))
        gb = g[bad_speed]
        speed_mm_s[bad_speed] = _positive_normal_from_uniform(u, t.mu_v[gb], t.sigma_v[gb])

    # Elevation: GEV by inversion.
    theta = _gev_from_uniform(u3, t.mu_theta[g], t.sigma_theta[g], t.shape_theta[g], t.gumbel)
    sin_p, cos_p = np.sin(phi_r), np.cos(phi_r)
    theta_rad = np.radians(theta)
    sin_t, cos_t = np.sin(theta_rad), np.cos(theta_rad)

    # Directions into the surface: redraw phi (within its sub-bin) and theta, then drop.
    # n = sin(a) x_hat + cos(a) (-d) in the local frame, so dir . n =
    # sin(a) cos(th) cos(ph) + cos(a) sin(th).
    sin_a = geometry.sin_a[0] if geometry.sin_a.size == 1 else geometry.sin_a[ev]
    cos_a = geometry.cos_a[0] if geometry.cos_a.size == 1 else geometry.cos_a[ev]
    bad = np.flatnonzero(sin_a * cos_t * cos_p + cos_a * sin_t <= 0.0)
    if bad.size and max_resample:
        bad = _redraw_into_surface(
            bad,
            i[bad],
            t,
            b[bad],
            g[bad],
            sin_a if np.ndim(sin_a) == 0 else sin_a[bad],
            cos_a if np.ndim(cos_a) == 0 else cos_a[bad],
            key_redraw,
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
    sl = slice(write_at, write_at + n)
    event[sl] = ev
    phi_deg = np.degrees(phi_r, out=out.phi_deg[sl])
    phi_deg[phi_deg <= -180.0] += 360.0  # (-180, 180]
    out.theta_deg[sl] = theta
    speed_m_s = np.multiply(speed_mm_s, 1.0e-3, out=out.speed_m_s[sl])
    vl = out.velocity_local_m_s[sl]
    horiz = speed_m_s * cos_t
    np.multiply(horiz, cos_p, out=vl[:, 0])
    np.multiply(horiz, sin_p, out=vl[:, 1])
    np.multiply(speed_m_s, sin_t, out=vl[:, 2])
    if geometry.frame_columns is not None:
        vw = out.velocity_m_s[sl]
        for c, axes in enumerate(geometry.frame_columns):
            vw[:, c] = vl[:, 0] * axes[0][ev] + vl[:, 1] * axes[1][ev] + vl[:, 2] * axes[2][ev]
    a0 = geometry.drop_radius_m[0] if geometry.drop_radius_m.size == 1 else geometry.drop_radius_m[ev]
    _lognormal_radii(z_radius, a0, out=out.radius_m[sl])
    return n, dropped_events


def _redraw_into_surface(
    bad, counter, t, bb, gb, sa, ca, key_redraw, max_resample, phi_r, theta, sin_p, cos_p, sin_t, cos_t
):
    """Redraw the azimuth (inside its sub-bin) and elevation of the droplets ``bad`` of a
    block, whose direction points into the surface, up to ``max_resample`` times; write the
    first draw that leaves the surface into ``phi_r, theta`` and their sines and cosines.
    ``counter`` are their droplet numbers in the call (candidate j of droplet i is word
    ``i max_resample + j`` of the redraw stream), ``bb, gb`` their sub-bins and table rows,
    ``sa, ca`` the sine and cosine of their inclination (arrays over ``bad``, or scalars).
    Returns the indices still pointing into the surface (to be dropped).

    All ``max_resample`` candidates of a droplet are drawn at once and the first one that
    leaves the surface is kept: the same law as redrawing one at a time until success.
    """
    k, r = bad.size, int(max_resample)
    w = _stream.words(key_redraw, counter[None, :] * np.uint64(r) + np.arange(r, dtype=np.uint64)[:, None])
    p_new = t.centre_rad[bb] + t.subbin_rad * (_stream.high_uniform(w) - 0.5)
    t_new = _gev_from_uniform(
        _stream.low_uniform(w), t.mu_theta[gb], t.sigma_theta[gb], t.shape_theta[gb], t.gumbel
    )
    sp, cp = np.sin(p_new), np.cos(p_new)
    t_rad = np.radians(t_new)
    st, ct = np.sin(t_rad), np.cos(t_rad)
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
        warm-up call (one chunk, at least 1,000 impacts) before the clock starts: compile time
        is the first-frame latency's.

    Returns
    -------
    float
        Impacts per second (wall clock, including building the output arrays: recycled
        blocks, :mod:`compositor._buffers`, so after the first chunk they cost no page faults).
    """
    from .model import load_material

    mat = load_material(material) if isinstance(material, str) else material
    chunk = int(chunk_events or n_events)
    # Warm-up: the kernels compile lazily, the into-surface redraw only when a droplet needs
    # one, which one impact may not have: at least 1,000 impacts (tens of thousands of
    # droplets) compile every path. One chunk's worth, so that the recycled output block
    # (compositor._buffers) the timed chunks reuse is paged in: the figure is the steady state, as in a
    # render, whose frames sample again and again (the first touch of a fresh 300 MB block
    # of wood droplets costs ~0.15 s on the development machine, 7 % of the timed run).
    sample_splashes(
        mat,
        alpha_deg,
        np.random.default_rng(seed),
        n_events=min(int(n_events), max(chunk, 1000)),
        backend=backend,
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
    blocks (:data:`_BLOCK_DROPLETS`) into one reused buffer: the baseline issue 17 measures the
    sampler against (the sampler itself no longer draws them from numpy: :mod:`._stream`)."""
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
    from scipy import stats  # here: importing it costs ~0.5 s, and a render never calls this

    w, mu, sd = _speed_mixture(material, alpha_deg, phi_lo_deg, subbin_deg, max_resample)
    v = np.asarray(speed_m_s, float).reshape(-1)[:, None] * 1e3
    p0 = stats.norm.cdf(0.0, mu, sd)
    cdf = np.clip((stats.norm.cdf(v, mu, sd) - p0) / (1.0 - p0), 0.0, 1.0)
    return (cdf @ w).reshape(np.shape(speed_m_s))


def sector_speed_pdf(
    material, alpha_deg, phi_lo_deg, speed_m_s, *, subbin_deg=SPLASH_SUBBIN_DEG, max_resample=4
):
    """Density [1/(m/s)] matching :func:`sector_speed_cdf`."""
    from scipy import stats  # here: importing it costs ~0.5 s, and a render never calls this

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
    from scipy import stats  # here: importing it costs ~0.5 s, and a render never calls this

    a = float(np.clip(alpha_deg, 0.0, SPLASH_MAX_MEASURED_INCLINATION_DEG))
    mu = float(material.evaluate("mu_N", a, phi_deg))
    sd = float(material.evaluate("sigma_N", a, phi_deg))
    k = np.asarray(k, float)
    upper = stats.norm.cdf(k + 0.5, mu, sd)
    lower = np.where(k <= 0, 0.0, stats.norm.cdf(k - 0.5, mu, sd))
    return upper - lower
