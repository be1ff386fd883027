"""Compiled per-droplet passes of the splash sampler (numba; issue 17).

The numpy implementation in :mod:`compositor.splash.sampler` (``backend="numpy"``) is the
reference. These kernels take the *same* uniforms in the same order (four per droplet:
sub-bin and azimuth, a Box-Muller pair for speed and log-radius, the GEV elevation; see
``sampler._draw_block``) and the redraws of non-positive speeds and of directions into the
surface are made by the reference's own numpy functions on the few droplets that need them,
so both backends draw from the same laws with the same random stream. What differs is
rounding: the kernels compute the Box-Muller sines and cosines in float64 (the reference:
float32), so speeds and elevations agree to ~1e-6 relative, not bit for bit.

Two passes per block of droplets, each one fused loop with no per-droplet temporaries:

* :func:`draw_droplets` — sub-bin, azimuth, speed, elevation and their sines and cosines,
  the into-surface test; counts what needs a redraw;
* :func:`write_droplets` — drops what still points into the surface, writes the outputs
  (azimuth in degrees, speed in m/s, local velocity, the rotation into the caller's frame,
  the log-normal radius) back to back.

Serial loops (no ``prange``): the sampler runs on the frame-prepare thread while the main
thread draws the previous frame (``nogil``), which already keeps both cores of the target
machine busy; the bench measures it on one core as the issue asks.
"""

from __future__ import annotations

import math

import numpy as np

from .._constants import SPLASH_DROPLET_LOG_SIGMA, SPLASH_DROPLET_MEDIAN_RADIUS_RATIO
from .._numba import njit

_F32_MINUS_TWO = np.float32(-2.0)
_TWO_PI = 2.0 * math.pi
_DEG = math.pi / 180.0
_RAD_TO_DEG = 180.0 / math.pi
_TINY = float(np.finfo(float).tiny)
_ONE_BELOW = float(np.nextafter(1.0, 0.0))
#: |shape| below which the GEV is its Gumbel limit (as ``sampler._GUMBEL_EPS``).
_GUMBEL_EPS = 1.0e-9
_LOG_SIGMA = float(SPLASH_DROPLET_LOG_SIGMA)
_MEDIAN_RATIO = float(SPLASH_DROPLET_MEDIAN_RADIUS_RATIO)


@njit
def _sincos(x, inv_step, step, mask, sin_tab, cos_tab):
    """(sin x, cos x): the table + Taylor scheme of ``sampler._sincos``, the same operations
    in the same order (so the same float64 results)."""
    k = np.rint(x * inv_step)
    idx = np.int64(k) & mask
    d = x - k * step
    d2 = d * d
    p = d2 * (-1.0 / 20.0)
    p += 1.0
    p *= d2
    p *= -1.0 / 6.0
    p += 1.0
    p *= d
    q = d2 * (-1.0 / 12.0)
    q += 1.0
    q *= d2
    q *= -0.5
    q += 1.0
    s0 = sin_tab[idx]
    c0 = cos_tab[idx]
    return s0 * q + c0 * p, c0 * q - s0 * p


#: Below this |t|, :func:`_expm1` sums its Taylor series (the first omitted term, t^7 / 7!,
#: is < 2e-13 of t there); above it exp(t) - 1 has lost at most 3 bits.
_EXPM1_SERIES_LIMIT = 0.125


@njit
def _expm1(t):
    """``exp(t) - 1`` to ~1e-15 relative (libm's expm1 costs 4x exp through numba here)."""
    if abs(t) < _EXPM1_SERIES_LIMIT:
        p = 1.0 / 120.0 + t * (1.0 / 720.0)
        return t * (1.0 + t * (0.5 + t * (1.0 / 6.0 + t * (1.0 / 24.0 + t * p))))
    return math.exp(t) - 1.0


@njit
def draw_droplets(
    u,
    ev,
    sec,
    inv,
    inner_edges,
    cdf_lo,
    inv_weight,
    centre_rad,
    mu_v,
    sigma_v,
    mu_theta,
    sigma_theta,
    shape_theta,
    k_sub,
    n_bins,
    n_sectors,
    subbin_rad,
    sin_a,
    cos_a,
    sin_tab,
    cos_tab,
    g_out,
    b_out,
    phi_out,
    sin_p_out,
    cos_p_out,
    speed_out,
    z_radius_out,
    theta_out,
    sin_t_out,
    cos_t_out,
    into_out,
):
    """Draw one block of droplets from its uniforms (fused; see the module docstring).

    Parameters
    ----------
    u : (4, n) float64
        The block's uniforms in [0, 1), as ``rng.random`` gives them.
    ev, sec : (n,) int
        Event and 20° sector of each droplet.
    inv : (E,) int64 or (0,)
        Unique-inclination index of each event; empty when all share one.
    inner_edges : (k_sub - 1, U * 18) float64
        The sector CDFs at their inner sub-bin edges.
    cdf_lo, inv_weight, mu_v, sigma_v, mu_theta, sigma_theta, shape_theta : (U * n_bins,) float64
        The sampler's per-(inclination, sub-bin) tables (``sampler._BinTables``).
    centre_rad : (n_bins,) float64
    sin_a, cos_a : (E,) or (1,) float64
        Inclination of each event (one value when shared).
    sin_tab, cos_tab : (1024,) float64
        The sine table of ``sampler._sincos``.
    g_out, b_out : (n,) int64
    phi_out, sin_p_out, cos_p_out, speed_out, z_radius_out, theta_out, sin_t_out, cos_t_out : (n,) float64
    into_out : (n,) bool
        Outputs: table row, sub-bin, azimuth [rad], speed [mm/s], elevation [deg], the standard
        normal of the log-radius, and whether the direction points into the surface.

    Returns
    -------
    n_nonpositive, n_into : int
        Droplets with a speed <= 0 (to be redrawn) and pointing into the surface.
    """
    n = ev.size
    n_tab = sin_tab.size
    step = _TWO_PI / n_tab
    inv_step = 1.0 / step
    tab_mask = n_tab - 1
    one_alpha = sin_a.size == 1
    n_nonpositive = 0
    n_into = 0
    for i in range(n):
        e = ev[i]
        s = sec[i]
        q = s if inv.size == 0 else inv[e] * n_sectors + s
        u0 = u[0, i]
        j = 0
        for m in range(k_sub - 1):
            if u0 >= inner_edges[m, q]:
                j += 1
        b = s * k_sub + j
        g = b if inv.size == 0 else inv[e] * n_bins + b
        g_out[i] = g
        b_out[i] = b

        # Azimuth: where u0 falls inside the sub-bin's share of the sector CDF.
        r = (u0 - cdf_lo[g]) * inv_weight[g]
        if r > _ONE_BELOW:
            r = _ONE_BELOW
        phi = centre_rad[b] + (r - 0.5) * subbin_rad
        sp, cp = _sincos(phi, inv_step, step, tab_mask, sin_tab, cos_tab)
        phi_out[i] = phi
        sin_p_out[i] = sp
        cos_p_out[i] = cp

        # Speed and log-radius: one Box-Muller pair (1 - u1 is in (0, 1]); its radial part in
        # float32 as the reference (logf is 2x faster than log here).
        radial = math.sqrt(_F32_MINUS_TWO * math.log(np.float32(1.0 - u[1, i])))
        zs, zc = _sincos(u[2, i] * _TWO_PI, inv_step, step, tab_mask, sin_tab, cos_tab)
        speed = mu_v[g] + sigma_v[g] * (zc * radial)
        speed_out[i] = speed
        if speed <= 0.0:
            n_nonpositive += 1
        z_radius_out[i] = zs * radial

        # Elevation: GEV by inversion, z = expm1(-shape log y) / shape, y = -log u3 ~ Exp(1)
        # (float64: its upper tail needs the bits), log y in float32 as the reference.
        y = -math.log(max(u[3, i], _TINY))
        shape = shape_theta[g]
        if abs(shape) < _GUMBEL_EPS:
            z = -math.log(y)
        else:
            z = _expm1(-shape * math.log(np.float32(y))) / shape
        theta = mu_theta[g] + sigma_theta[g] * z
        st, ct = _sincos(theta * _DEG, inv_step, step, tab_mask, sin_tab, cos_tab)
        theta_out[i] = theta
        sin_t_out[i] = st
        cos_t_out[i] = ct

        # dir . n = sin(a) cos(th) cos(ph) + cos(a) sin(th) (n in the local frame).
        ea = 0 if one_alpha else e
        into = ct * cp * sin_a[ea] + st * cos_a[ea] <= 0.0
        into_out[i] = into
        if into:
            n_into += 1
    return n_nonpositive, n_into


@njit
def write_droplets(
    ev,
    dropped,
    phi,
    theta,
    speed_mm_s,
    z_radius,
    sin_p,
    cos_p,
    sin_t,
    cos_t,
    frame,
    drop_radius_m,
    write_at,
    event_out,
    phi_deg_out,
    theta_out,
    speed_out,
    vl_out,
    vw_out,
    radius_out,
):
    """Write the block's kept droplets from ``write_at`` on; returns how many.

    Parameters
    ----------
    ev : (n,) int64
        Event of each droplet (may be a view of ``event_out`` at or after ``write_at``:
        writing runs ahead of reading, never past it).
    dropped : (n,) bool
        Droplets still pointing into the surface after the redraws (not written).
    phi, theta, speed_mm_s, z_radius, sin_p, cos_p, sin_t, cos_t : (n,) float64
        From :func:`draw_droplets` after the redraws.
    frame : (3, 3, E) float64 or (0, 0, 0)
        ``frame[c]`` = the c-th components of (x_hat, y_hat, -d) of each event; empty for
        output in the local frame only.
    drop_radius_m : (E,) or (1,) float64
        Radius of the impacting drop.
    event_out, phi_deg_out, theta_out, speed_out, radius_out : (M,)
    vl_out, vw_out : (M, 3) float64
        Outputs (``vw_out`` unused when ``frame`` is empty).
    """
    n = ev.size
    one_a0 = drop_radius_m.size == 1
    rotate = frame.shape[2] > 0
    k = write_at
    for i in range(n):
        if dropped[i]:
            continue
        e = ev[i]
        event_out[k] = e
        pd = phi[i] * _RAD_TO_DEG
        if pd <= -180.0:
            pd += 360.0  # (-180, 180]
        phi_deg_out[k] = pd
        theta_out[k] = theta[i]
        s = speed_mm_s[i] * 1.0e-3
        speed_out[k] = s
        horiz = s * cos_t[i]
        v0 = horiz * cos_p[i]
        v1 = horiz * sin_p[i]
        v2 = s * sin_t[i]
        vl_out[k, 0] = v0
        vl_out[k, 1] = v1
        vl_out[k, 2] = v2
        if rotate:
            for c in range(3):
                acc = v0 * frame[c, 0, e]
                acc += v1 * frame[c, 1, e]
                acc += v2 * frame[c, 2, e]
                vw_out[k, c] = acc
        a0 = drop_radius_m[0] if one_a0 else drop_radius_m[e]
        radius_out[k] = math.exp(z_radius[i] * _LOG_SIGMA) * a0 * _MEDIAN_RATIO
        k += 1
    return k - write_at
