"""Compiled per-droplet passes of the splash sampler (numba; issue 17).

The numpy implementation in :mod:`compositor.splash.sampler` (``backend="numpy"``) is the
reference. These kernels take the *same* uniforms in the same order (four per droplet:
sub-bin and azimuth, a Box-Muller pair for speed and log-radius, the GEV elevation; see
``sampler._draw_block``) and the redraws of non-positive speeds and of directions into the
surface are made by the reference's own numpy functions on the few droplets that need them,
so both backends draw from the same laws with the same random stream. What differs is
rounding: the kernels compute the Box-Muller pair and the GEV transform in float64 (with the
inline log and exp of :mod:`compositor._numba`; the reference: float32 where it only shapes a
variate's law), so speeds and elevations agree to ~1e-6 relative, not bit for bit.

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
from .._numba import _INV_LN2, _LN2_HI, _LN2_LO, _bits_f64, fast_exp, fast_log, njit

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


#: Below this |t|, :func:`_expm1_vec` sums its Taylor series (the first omitted term, t^7 / 7!,
#: is < 2e-13 of t there); above it exp(t) - 1 has lost at most 3 bits.
_EXPM1_SERIES_LIMIT = 0.125

#: :func:`_expm1_vec` clamps its argument here, inside the range of the inline exp. Only a GEV
#: shape far outside any fitted range (|shape log y| > 700) reaches it; its elevation is then
#: ~1e304 deg instead of inf, which the into-surface test and the output treat alike.
_EXPM1_CLAMP = 699.0


@njit
def _expm1_vec(t):
    """``exp(t) - 1`` to ~1e-14 relative, without branches (both forms computed, one kept),
    so a loop of it vectorises; libm's expm1 costs 4x exp through numba here."""
    tc = min(max(t, -_EXPM1_CLAMP), _EXPM1_CLAMP)
    p = 1.0 / 120.0 + tc * (1.0 / 720.0)
    series = tc * (1.0 + tc * (0.5 + tc * (1.0 / 6.0 + tc * (1.0 / 24.0 + tc * p))))
    k = np.rint(tc * _INV_LN2)
    r = tc - k * _LN2_HI - k * _LN2_LO
    q = 1.0 / 39916800.0
    q = q * r + 1.0 / 3628800.0
    q = q * r + 1.0 / 362880.0
    q = q * r + 1.0 / 40320.0
    q = q * r + 1.0 / 5040.0
    q = q * r + 1.0 / 720.0
    q = q * r + 1.0 / 120.0
    q = q * r + 1.0 / 24.0
    q = q * r + 1.0 / 6.0
    q = q * r + 0.5
    q = q * r + 1.0
    q = q * r + 1.0
    ex = q * _bits_f64((np.int64(k) + 1023) << 52) - 1.0
    return series if abs(tc) < _EXPM1_SERIES_LIMIT else ex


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
    # The logarithms first, in a loop of their own that LLVM vectorises (no gathers, no
    # calls): inside the per-droplet loop below their long dependency chains made it
    # latency-bound (3x slower). z_radius_out holds the Box-Muller radius and theta_out
    # log(-log u3) until the main loop overwrites them.
    for i in range(n):
        z_radius_out[i] = math.sqrt(-2.0 * fast_log(1.0 - u[1, i]))  # 1 - u1 is in (0, 1]
        theta_out[i] = fast_log(-fast_log(max(u[3, i], _TINY)))
    for i in range(n):
        e = ev[i]
        s = np.int64(sec[i])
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

        # Speed and log-radius: one Box-Muller pair.
        radial = z_radius_out[i]
        zs, zc = _sincos(u[2, i] * _TWO_PI, inv_step, step, tab_mask, sin_tab, cos_tab)
        speed = mu_v[g] + sigma_v[g] * (zc * radial)
        speed_out[i] = speed
        if speed <= 0.0:
            n_nonpositive += 1
        z_radius_out[i] = zs * radial

        # Elevation: GEV by inversion, z = expm1(-shape log y) / shape, y = -log u3 ~ Exp(1);
        # its exponent t here (z = t in the Gumbel limit), the rest in the loops below.
        log_y = theta_out[i]
        shape = shape_theta[g]
        theta_out[i] = -log_y if abs(shape) < _GUMBEL_EPS else -shape * log_y
        sin_t_out[i] = shape

    # expm1 and the division, branch-free so that LLVM vectorises them (as the logarithms).
    for i in range(n):
        t = theta_out[i]
        shape = sin_t_out[i]
        gumbel = abs(shape) < _GUMBEL_EPS
        ex = _expm1_vec(t)
        theta_out[i] = t if gumbel else ex / (1.0 if gumbel else shape)

    for i in range(n):
        g = g_out[i]
        theta = mu_theta[g] + sigma_theta[g] * theta_out[i]
        st, ct = _sincos(theta * _DEG, inv_step, step, tab_mask, sin_tab, cos_tab)
        theta_out[i] = theta
        sin_t_out[i] = st
        cos_t_out[i] = ct

        # dir . n = sin(a) cos(th) cos(ph) + cos(a) sin(th) (n in the local frame).
        ea = 0 if one_alpha else ev[i]
        into = ct * cos_p_out[i] * sin_a[ea] + st * cos_a[ea] <= 0.0
        into_out[i] = into
        if into:
            n_into += 1
    return n_nonpositive, n_into


@njit
def _gev_quantile(u, loc, scale, shape):
    """GEV(loc, scale, shape) at the uniform ``u`` (``sampler._gev_from_uniform``, float64)."""
    log_y = fast_log(-fast_log(max(u, _TINY)))
    if abs(shape) < _GUMBEL_EPS:
        return loc - scale * log_y
    return loc + scale * (_expm1_vec(-shape * log_y) / shape)


@njit
def redraw_into_surface(
    bad,
    phi_u,
    theta_u,
    ev,
    b,
    g,
    centre_rad,
    subbin_rad,
    mu_theta,
    sigma_theta,
    shape_theta,
    sin_a,
    cos_a,
    sin_tab,
    cos_tab,
    phi,
    theta,
    sin_p,
    cos_p,
    sin_t,
    cos_t,
    into,
):
    """``sampler._redraw_into_surface`` in one loop: droplet ``bad[c]`` tries the candidates
    ``phi_u[:, c]`` (azimuth in its sub-bin) and ``theta_u[:, c]`` (GEV elevation) in order and
    keeps the first that leaves the surface; ``into`` is cleared for those that found one.

    Parameters
    ----------
    bad : (k,) int64
        Droplets of the block whose direction points into the surface.
    phi_u, theta_u : (r, k) float64
        The reference's uniforms, drawn in its order (all of ``phi_u``, then ``theta_u``).

    Returns
    -------
    int
        Droplets still pointing into the surface (to be dropped).
    """
    n_tab = sin_tab.size
    step = _TWO_PI / n_tab
    inv_step = 1.0 / step
    tab_mask = n_tab - 1
    one_alpha = sin_a.size == 1
    left = 0
    for c in range(bad.size):
        i = bad[c]
        gi = g[i]
        ea = 0 if one_alpha else ev[i]
        found = False
        for j in range(phi_u.shape[0]):
            ph = centre_rad[b[i]] + subbin_rad * (phi_u[j, c] - 0.5)
            th = _gev_quantile(theta_u[j, c], mu_theta[gi], sigma_theta[gi], shape_theta[gi])
            sp, cp = _sincos(ph, inv_step, step, tab_mask, sin_tab, cos_tab)
            st, ct = _sincos(th * _DEG, inv_step, step, tab_mask, sin_tab, cos_tab)
            if sin_a[ea] * ct * cp + cos_a[ea] * st > 0:
                phi[i] = ph
                theta[i] = th
                sin_p[i] = sp
                cos_p[i] = cp
                sin_t[i] = st
                cos_t[i] = ct
                into[i] = False
                found = True
                break
        if not found:
            left += 1
    return left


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
    droplet_state,
    event_out,
    droplet_out,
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
    droplet_state : (2,) int64
        (event of the last droplet written, its index + 1), carried from block to block.
    event_out, droplet_out, phi_deg_out, theta_out, speed_out, radius_out : (M,)
    vl_out, vw_out : (M, 3) float64
        Outputs (``vw_out`` unused when ``frame`` is empty).
    """
    n = ev.size
    one_a0 = drop_radius_m.size == 1
    rotate = frame.shape[2] > 0
    k = write_at
    last_event = droplet_state[0]
    index = droplet_state[1]
    for i in range(n):
        if dropped[i]:
            continue
        e = ev[i]
        event_out[k] = e
        if e != last_event:  # events are non-decreasing
            last_event = e
            index = 0
        droplet_out[k] = index
        index += 1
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
        radius_out[k] = fast_exp(z_radius[i] * _LOG_SIGMA) * a0 * _MEDIAN_RATIO
        k += 1
    droplet_state[0] = last_event
    droplet_state[1] = index
    return k - write_at


@njit
def expand_counts(counts):
    """Event and sector of every droplet from the per-sector counts, in order.

    Parameters
    ----------
    counts : (E, 18) int64
        Droplets drawn in each sector of each impact (>= 0).

    Returns
    -------
    event : (M,) int64
    sector : (M,) uint8
    """
    total = 0
    for e in range(counts.shape[0]):
        for s in range(counts.shape[1]):
            total += counts[e, s]
    event = np.empty(total, np.int64)
    sector = np.empty(total, np.uint8)
    k = 0
    for e in range(counts.shape[0]):
        for s in range(counts.shape[1]):
            for _ in range(counts[e, s]):
                event[k] = e
                sector[k] = s
                k += 1
    return event, sector
