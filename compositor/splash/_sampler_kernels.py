"""The splash sampler's per-droplet draw as one compiled pass (numba; issue 17).

:func:`sample_droplets` makes every droplet of a sampler call in one compiled call, with no
Python between splashes and no arrays beyond a scratch of 256 droplets that stays in the
core's caches (:data:`CHUNK_DROPLETS`, a few loops over each chunk, see there): it
derives the droplet's four uniforms from the call's key by counter (:mod:`._stream`), picks
its sub-bin and azimuth, draws its speed (redrawing a non-positive one from the truncated
law), its elevation, tests the direction against the surface (redrawing it up to
``max_resample`` times, then dropping it), and writes its outputs, rotated into the caller's
frame, back to back. The numpy implementation in :mod:`compositor.splash.sampler`
(``backend="numpy"``) is the reference: it derives the same uniforms from the same counters,
so both give the same droplets from one seed, to ~1e-9 relative (the kernel's sines and
cosines are the inline polynomials below, to float64 precision; its logarithms and
exponentials, which only shape a variate's law, are cut to ~1e-9; the reference's are numpy's;
the transforms may fuse a multiply and an add, :data:`njit_fma`).

Serial loop (no ``prange``): the sampler runs on the frame-prepare thread while the main
thread draws the previous frame (``nogil``), which already keeps both cores of the target
machine busy; the bench measures it on one core, as issue 17 asks. Every droplet's
randomness depends only on (key, droplet index), so a parallel split would not change the
stream.
"""

from __future__ import annotations

import math

import numpy as np

from .._constants import SPLASH_DROPLET_LOG_SIGMA, SPLASH_DROPLET_MEDIAN_RADIUS_RATIO
from .._numba import _INV_LN2, _LN2_HI, _LN2_LO, _SQRT2, _bits_f64, _f64_bits, njit, numba
from . import _stream

#: The decorator of the transforms (every function below but :func:`sample_droplets` and the
#: stream's :func:`_word`, :func:`_high`, :func:`_low`): :data:`compositor._numba.njit` plus
#: fastmath's ``contract`` flag only, which lets LLVM fuse a multiply and an add into one FMA
#: (one rounding instead of two: each fused operation is as exact or more than numpy's). No
#: reassociation (the Cody-Waite reductions below depend on the order of their operations),
#: no finite-math or reciprocal flags. The droplet walk, the azimuth and the outputs' unit
#: conversions stay in :func:`sample_droplets` without it, so the azimuth rounds exactly as
#: the numpy reference's (the tests compare it bit for bit). Measured: 7 % of the kernel.
njit_fma = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})

_TWO_PI = 2.0 * math.pi
_DEG = math.pi / 180.0
_RAD_TO_DEG = 180.0 / math.pi
_ONE_BELOW = float(np.nextafter(1.0, 0.0))
#: |shape| below which the GEV is its Gumbel limit (as ``sampler._GUMBEL_EPS``).
_GUMBEL_EPS = 1.0e-9
_LOG_SIGMA = float(SPLASH_DROPLET_LOG_SIGMA)
_MEDIAN_RATIO = float(SPLASH_DROPLET_MEDIAN_RADIUS_RATIO)
_TINY = float(np.finfo(float).tiny)

_GAMMA = np.uint64(_stream.GAMMA)
_M1 = np.uint64(_stream.MIX_M1)
_M2 = np.uint64(_stream.MIX_M2)
_ONE_U64 = np.uint64(1)
_SH30 = np.uint64(30)
_SH27 = np.uint64(27)
_SH31 = np.uint64(31)
_SH32 = np.uint64(32)
_LOW32 = np.uint64(0xFFFFFFFF)
_UNIT = _stream.HALF_WORD_UNIT


@njit
def _word(key, n):
    """Word ``n`` (uint64) of stream ``key`` (uint64): ``_stream.words``."""
    z = (n + _ONE_U64) * _GAMMA + key
    z = (z ^ (z >> _SH30)) * _M1
    z = (z ^ (z >> _SH27)) * _M2
    return z ^ (z >> _SH31)


#: The bits of 2^52 and the float64 2^52 - 1/2: for a 32-bit word w, the float64 with bits
#: ``_TWO52_BITS | w`` is exactly 2^52 + w, and less ``_TWO52_LESS_HALF`` exactly w + 1/2 (a
#: representable difference: IEEE's subtraction returns it unrounded). The same value as
#: ``float64(w) + 0.5``, bit for bit, but in integer and float vector operations: AVX2 has no
#: uint64 -> float64 vector conversion, and LLVM had made each one an extract and a scalar
#: conversion (measured: a third of the uniforms' sweep).
_TWO52_BITS = np.uint64(0x4330000000000000)
_TWO52_LESS_HALF = 2.0**52 - 0.5


@njit
def _high(w):
    return (_bits_f64(np.int64(_TWO52_BITS | (w >> _SH32))) - _TWO52_LESS_HALF) * _UNIT


@njit
def _low(w):
    return (_bits_f64(np.int64(_TWO52_BITS | (w & _LOW32))) - _TWO52_LESS_HALF) * _UNIT


# ---------------------------------------------------------------------- sine and cosine
# fdlibm's kernels (__kernel_sin, __kernel_cos: minimax on |r| <= pi/4, error < 1 ulp) after a
# Cody-Waite reduction by pi/2 in two parts (pio2_1 exact in 33 bits), exact to ~1e-16 x the
# quadrant number: the sampler's angles are below a few thousand radians. Inline and
# branch-free (the quadrant by selects), where libm's sin and cos are calls (5x the cost).
_PIO2_HI = 1.57079632673412561417e00
_PIO2_LO = 6.07710050650619224932e-11
_TWO_OVER_PI = 2.0 / math.pi
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


#: 2^52 + 1023: added to an integer-valued float64 k (|k| < 1023), its bits' low 11 hold the
#: biased exponent k + 1023 (and subtracted from such bits, the exponent of a float64 as a
#: float64): the exponent arithmetic below stays in float64 and vectorises (AVX2 has no
#: conversion between float64 and int64 vectors; LLVM made each one two scalar ones).
_EXP_MAGIC = 4503599627371519.0
_EXP_MAGIC_BITS = 0x4330000000000000


@njit_fma
def _by_quadrant(k, s, c):
    """(sin x, cos x) from the sine and cosine (s, c) of x - k pi / 2, k integer-valued:
    the quadrant ``k mod 4`` as a float (exact), by selects (vectorisable, no int conversion)."""
    q = k - 4.0 * np.floor(0.25 * k)  # 0, 1, 2 or 3
    odd = q == 1.0 or q == 3.0
    sq = c if odd else s
    cq = s if odd else c
    sin_x = -sq if q >= 2.0 else sq
    cos_x = -cq if (q == 1.0 or q == 2.0) else cq
    return sin_x, cos_x


@njit_fma
def sincos(x):
    """(sin x, cos x) of a float64 |x| < 1e6 (see above), to ~1e-16 absolute."""
    k = np.rint(x * _TWO_OVER_PI)
    r = x - k * _PIO2_HI - k * _PIO2_LO
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    return _by_quadrant(k, s, c)


@njit_fma
def _sincos_poly(r):
    """(sin r, cos r) of a float64 |r| <= pi/4 (fdlibm's kernels, < 1 ulp)."""
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    return s, c


@njit_fma
def sincos_turn(u):
    """(sin 2 pi u, cos 2 pi u) of a float64 u in [0, 1], to ~1e-16 absolute.

    The Box-Muller angle as a fraction of a turn: its quadrant is ``rint(4 u)`` and the
    remainder ``4 u - rint(4 u)`` is exact in float64 (4 u is exact, and so is the difference
    of two floats within a factor 2 of each other or of an integer of its binade), so the only
    rounding before the polynomials is the product by pi/2: no Cody-Waite reduction needed.
    """
    t = 4.0 * u
    k = np.rint(t)
    r = (t - k) * (0.5 * math.pi)
    s, c = _sincos_poly(r)
    return _by_quadrant(k, s, c)


#: Below this |t|, :func:`_expm1_law` sums its Taylor series to t^6 (the first omitted term,
#: t^7 / 7!, is < 1e-9 of t there); above it exp(t) - 1 has lost at most 3 bits.
_EXPM1_SERIES_LIMIT = 0.125

#: :func:`_expm1_law` clamps its argument here, inside the range of the inline exp. Only a GEV
#: shape far outside any fitted range (|shape log y| > 700) reaches it; its elevation is then
#: ~1e304 deg instead of inf, which the into-surface test and the output treat alike.
_EXPM1_CLAMP = 699.0


#: :func:`_exp_law` clamps its argument here (the log-radius normal's exponent 0.5 z is below
#: 3.4: |z| <= 6.8, ._stream).
_EXP_SMALL_LIMIT = 700.0


# ---------------------------------------------------------------------- law-precision log and exp
# The transforms that only shape a variate's law (the Box-Muller radius, the GEV quantile, the
# log-normal radius factor) need far less than float64's 1e-16: their error only moves each
# sample by ~1e-9 of its spread, which no sample can resolve. These are the inline log and exp
# of compositor._numba with the series cut there (measured: log <= 2e-9 relative over
# 1e-300..1e300, expm1 <= 1e-9 relative over |t| <= 50), which makes the vectorised chunk loop
# ~15 % shorter. The returned angles' sines and cosines keep full precision (sincos).
@njit_fma
def _log_law(x):
    """log of a positive, normal, finite float64 to ~2e-9 relative (``fast_log``, series to s^9)."""
    bits = _f64_bits(x)
    ef = _bits_f64(_EXP_MAGIC_BITS | ((bits >> 52) & 0x7FF)) - _EXP_MAGIC  # the exponent
    m = _bits_f64((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    ef = ef + 1.0 if big else ef
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    p = 1.0 / 9.0
    p = p * s2 + 1.0 / 7.0
    p = p * s2 + 1.0 / 5.0
    p = p * s2 + 1.0 / 3.0
    return ef * _LN2_HI + (2.0 * s + (2.0 * s * s2 * p + ef * _LN2_LO))


@njit_fma
def _exp_core(x):
    """exp of |x| <= 700 to ~1e-9 relative: Taylor of e^r to r^8, |r| <= ln(2)/2."""
    k = np.rint(x * _INV_LN2)
    r = x - k * _LN2_HI - k * _LN2_LO
    q = 1.0 / 40320.0
    q = q * r + 1.0 / 5040.0
    q = q * r + 1.0 / 720.0
    q = q * r + 1.0 / 120.0
    q = q * r + 1.0 / 24.0
    q = q * r + 1.0 / 6.0
    q = q * r + 0.5
    q = q * r + 1.0
    q = q * r + 1.0
    return q * _bits_f64(_f64_bits(k + _EXP_MAGIC) << 52)  # 2^k: |k| <= 1010


@njit_fma
def _expm1_law(t):
    """``exp(t) - 1`` to ~1e-9 relative, branch-free (both forms computed, one kept)."""
    tc = min(max(t, -_EXPM1_CLAMP), _EXPM1_CLAMP)
    series = tc * (
        1.0 + tc * (0.5 + tc * (1.0 / 6.0 + tc * (1.0 / 24.0 + tc * (1.0 / 120.0 + tc * (1.0 / 720.0)))))
    )
    return series if abs(tc) < _EXPM1_SERIES_LIMIT else _exp_core(tc) - 1.0


@njit_fma
def _exp_law(x):
    """exp of |x| < 700 to ~1e-9 relative, branch-free (clamped)."""
    return _exp_core(min(max(x, -_EXP_SMALL_LIMIT), _EXP_SMALL_LIMIT))


@njit_fma
def gev_quantile(u, loc, scale, shape):
    """GEV(loc, scale, shape) at the uniform ``u`` in (0, 1) (``sampler._gev_from_uniform``)."""
    log_y = _log_law(-_log_law(u))
    if abs(shape) < _GUMBEL_EPS:
        return loc - scale * log_y
    return loc + scale * (_expm1_law(-shape * log_y) / shape)


# ---------------------------------------------------------------------- the truncated normal
# Acklam's rational approximation of the normal quantile (relative error < 1.2e-9), refined by
# one Halley step on erfc, which brings it to float64 precision (Acklam 2003, "An algorithm
# for computing the inverse normal cumulative distribution function"). Only the few
# non-positive speeds (a fraction ~ndtr(-mu_v / sigma_v), 3e-5 for wood) take this path.
_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02, 1.383577518672690e02)
_A4, _A5 = -3.066479806614716e01, 2.506628277459239e00
_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02, 6.680131188771972e01)
_B4 = -1.328068155288572e01
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00, -2.549732539343734e00)
_C4_, _C5_ = 4.374664141464968e00, 2.938163982698783e00
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)
_P_LOW = 0.02425
_SQRT_2PI = math.sqrt(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)


@njit_fma
def _ndtr(x):
    return 0.5 * math.erfc(-x * _INV_SQRT2)


@njit_fma
def _ndtri(p):
    """The standard normal quantile at p in (0, 1)."""
    if p < _P_LOW or p > 1.0 - _P_LOW:
        q = math.sqrt(-2.0 * math.log(p if p < _P_LOW else 1.0 - p))
        x = (((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C4_) * q + _C5_) / (
            (((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0
        )
        if p > 1.0 - _P_LOW:
            x = -x
    else:
        q = p - 0.5
        r = q * q
        x = (((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A4) * r + _A5) * q
        x /= ((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B4) * r + 1.0
    e = _ndtr(x) - p
    u = e * _SQRT_2PI * math.exp(0.5 * x * x)
    return x - u / (1.0 + 0.5 * x * u)


@njit_fma
def positive_normal(u, mean, std):
    """Gaussian(mean, std) truncated to > 0 at the uniform ``u`` by upper-tail inversion,
    ``mean - std ndtri(u P(V > 0))`` (``sampler._redraw_nonpositive``), at least ``tiny``."""
    q = max(u * _ndtr(mean / std), _TINY)
    return max(mean - std * _ndtri(q), _TINY)


# ---------------------------------------------------------------------- the droplets
#: Columns of :func:`sample_droplets`' packed table rows.
(_R_CDF_LO, _R_INV_WEIGHT, _R_MU_V, _R_SIGMA_V, _R_MU_T, _R_SIGMA_T, _R_SHAPE, _R_INV_SHAPE,
 _R_CENTRE, _R_SIN_C, _R_COS_C) = range(11)  # fmt: skip
_ROW_WIDTH = 11

#: Droplets per chunk of :func:`sample_droplets`: its scratch rows (a few dozen bytes per
#: droplet) stay in the core's L1 cache.
CHUNK_DROPLETS = 256


@njit_fma
def _transform_chunk(
    n,
    gumbel,
    u1,
    u2,
    u3,
    mu_v,
    sigma_v,
    mu_t,
    sigma_t,
    shape_t,
    inv_shape_t,
    sin_a,
    cos_a,
    delta,
    sc,
    cc,
    speed,
    theta,
    v0,
    v1,
    v2,
    radius_factor,
    facing,
):
    """The chunk's arithmetic, branch-free so that LLVM vectorises it: the Box-Muller pair,
    the GEV quantile, the direction's sines and cosines, the velocity, the radius factor and
    the into-surface test.

    Six sweeps over the chunk, each a short dependency chain: in one loop a droplet's chain
    (log, log, expm1, then the elevation's sine and cosine, then the into-surface test) was
    longer than the core's reorder window holds, so it could not overlap the next droplets'
    and waited on latency (measured: the same arithmetic in six sweeps takes 13.5 ns per
    droplet on the development machine's L1-resident chunk, in one loop 21.5 ns).

    Parameters
    ----------
    n : int
        Droplets of the chunk.
    gumbel : bool
        Whether some table row has |shape| < 1e-9 (the Gumbel limit).
    u1, u2, u3 : (n,) float64
        Uniforms in (0, 1).
    mu_v, sigma_v, mu_t, sigma_t, shape_t : (n,) float64
        The droplet's surfaces; ``inv_shape_t`` 1 / shape (1 in the Gumbel limit: a product
        vectorises better than a division).
    sin_a, cos_a : (n,) float64
        Its impact's inclination.
    delta : (n,) float64
        Azimuth less its sub-bin's centre [rad], |delta| <= half a sub-bin (<= 10 deg).
    sc, cc : (n,) float64
        Sine and cosine of the sub-bin's centre: the azimuth's sine and cosine are
        ``sin(c + delta)``, ``cos(c + delta)`` by the addition theorem, with delta inside
        the polynomials' range (no reduction).
    speed, theta, v0, v1, v2, radius_factor, facing : (n,) float64
        Outputs: speed [mm/s, may be <= 0], elevation [deg], the local velocity [m/s] at that
        speed, ``exp(SPLASH_DROPLET_LOG_SIGMA z)`` of the log-radius normal z, and
        ``dir . n`` (<= 0: into the surface). ``theta`` and ``radius_factor`` hold
        intermediates between the sweeps.
    """
    # log y, y = -log u3 ~ Exp(1), in two sweeps; then the GEV quantile.
    for j in range(n):
        theta[j] = -_log_law(u3[j])
    for j in range(n):
        theta[j] = _log_law(theta[j])
    for j in range(n):
        shape = shape_t[j]
        log_y = theta[j]
        small = gumbel and abs(shape) < _GUMBEL_EPS
        z = -log_y if small else _expm1_law(-shape * log_y) * inv_shape_t[j]
        theta[j] = mu_t[j] + sigma_t[j] * z
    # The Box-Muller radius, then the pair (speed, log-radius).
    for j in range(n):
        radius_factor[j] = math.sqrt(-2.0 * _log_law(u1[j]))
    for j in range(n):
        radial = radius_factor[j]
        zs, zc = sincos_turn(u2[j])
        speed[j] = mu_v[j] + sigma_v[j] * (zc * radial)
        radius_factor[j] = _exp_law(zs * radial * _LOG_SIGMA)
    # The direction, the velocity and the into-surface test.
    for j in range(n):
        th = theta[j]
        sd, cd = _sincos_poly(delta[j])
        sp = sc[j] * cd + cc[j] * sd
        cp = cc[j] * cd - sc[j] * sd
        st, ct = sincos(th * _DEG)
        v = speed[j] * 1.0e-3
        horiz = v * ct
        v0[j] = horiz * cp
        v1[j] = horiz * sp
        v2[j] = v * st
        facing[j] = sin_a[j] * ct * cp + cos_a[j] * st


@njit
def sample_droplets(
    counts,
    key,
    key_redraw,
    key_speed,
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
    inv_shape_theta,
    k_sub,
    subbin_rad,
    sin_a,
    cos_a,
    frame,
    drop_radius_m,
    max_resample,
    event_out,
    droplet_out,
    phi_deg_out,
    theta_out,
    speed_out,
    vl_out,
    vw_out,
    radius_out,
):
    """Draw and write every droplet of a sampler call; returns how many were kept.

    Chunks of :data:`CHUNK_DROPLETS` droplets in four steps: the uniforms (a sweep of their
    own), the walk over (event, sector) (another: its branch at each sector's end mispredicts),
    then sub-bin, azimuth and the packed table row (scalar: gathers); the transforms
    (:func:`_transform_chunk`, six vectorised sweeps); the rare redraws, in place (scalar:
    branches); the outputs, a straight vectorised copy through views of the chunk's rows when
    the chunk dropped no droplet (else a scalar loop that compacts them). In one loop the
    transforms' long dependency chains made it latency-bound (3-4x slower); splitting the
    first step and packing the table rows took ~8 % more off (docs/performance.md).

    Parameters
    ----------
    counts : (E, 18) int64
        Droplets of each sector of each impact (>= 0).
    key, key_redraw, key_speed : uint64
        The call's stream keys (:mod:`._stream`).
    inv : (E,) int64 or (0,)
        Unique-inclination index of each event; empty when all share one.
    inner_edges : (k_sub - 1, U * 18) float64
        The sector CDFs at their inner sub-bin edges.
    cdf_lo, inv_weight, mu_v, sigma_v, mu_theta, sigma_theta, shape_theta : (U * n_bins,) float64
        The sampler's per-(inclination, sub-bin) tables (``sampler._BinTables``).
    inv_shape_theta : (U * n_bins,) float64
        1 / shape_theta (1 where |shape_theta| < 1e-9, the Gumbel limit).
    centre_rad : (n_bins,) float64
    k_sub : int
        Sub-bins per sector.
    subbin_rad : float
    sin_a, cos_a : (E,) or (1,) float64
        Inclination of each event (one value when shared).
    frame : (3, 3, E) float64 or (0, 0, 0)
        ``frame[c]`` = the c-th components of (x_hat, y_hat, -d) of each event; empty for
        output in the local frame only.
    drop_radius_m : (E,) or (1,) float64
        Radius of the impacting drop.
    max_resample : int
        Redraws of a direction into the surface before the droplet is dropped.
    event_out, droplet_out, phi_deg_out, theta_out, speed_out, radius_out : (M,)
    vl_out, vw_out : (M, 3) float64
        Outputs, M = counts.sum() (``vw_out`` unused when ``frame`` is empty); the first
        (returned) many are written.

    Returns
    -------
    int
        Droplets kept (the others pointed into the surface after every redraw).
    """
    n_events = counts.shape[0]
    n_sectors = counts.shape[1]
    n_bins = n_sectors * k_sub
    one_alpha = sin_a.size == 1
    one_a0 = drop_radius_m.size == 1
    rotate = frame.shape[2] > 0
    gumbel = False
    for x in shape_theta:
        gumbel = gumbel or abs(x) < _GUMBEL_EPS
    n_resample = np.uint64(max(max_resample, 0))
    cap = CHUNK_DROPLETS
    ev = np.empty(cap, np.int64)
    bb = np.empty(cap, np.int64)
    nth = np.empty(cap, np.int64)  # the droplet's number in its event before any drop
    dropped = np.zeros(cap, np.bool_)
    f = np.empty((21, cap))
    u1, u2, u3, t_mu_v, t_sigma_v, t_mu_t, t_sigma_t, t_shape = f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7]
    t_inv_shape, t_sa, t_ca, phi, speed, theta = f[8], f[9], f[10], f[11], f[12], f[13]
    v0, v1, v2, radius_factor, facing, delta, t_sc = f[14], f[15], f[16], f[17], f[18], f[19], f[20]
    t_cc = np.empty(cap)
    u0s = np.empty(cap)
    qs = np.empty(cap, np.int64)  # the droplet's sector
    # Sine and cosine of each sub-bin's centre (the azimuth's by the addition theorem).
    sin_c = np.empty(centre_rad.size)
    cos_c = np.empty(centre_rad.size)
    for b in range(centre_rad.size):
        sin_c[b], cos_c[b] = sincos(centre_rad[b])
    a0_one = drop_radius_m[0] * _MEDIAN_RATIO if one_a0 else 0.0
    # Each (inclination, sub-bin) row's table entries side by side (one index and one or two
    # cache lines per droplet, where eleven arrays cost an address each).
    rows = np.empty((cdf_lo.size, _ROW_WIDTH))
    for g in range(cdf_lo.size):
        b = g % n_bins
        rows[g, _R_CDF_LO] = cdf_lo[g]
        rows[g, _R_INV_WEIGHT] = inv_weight[g]
        rows[g, _R_MU_V] = mu_v[g]
        rows[g, _R_SIGMA_V] = sigma_v[g]
        rows[g, _R_MU_T] = mu_theta[g]
        rows[g, _R_SIGMA_T] = sigma_theta[g]
        rows[g, _R_SHAPE] = shape_theta[g]
        rows[g, _R_INV_SHAPE] = inv_shape_theta[g]
        rows[g, _R_CENTRE] = centre_rad[b]
        rows[g, _R_SIN_C] = sin_c[b]
        rows[g, _R_COS_C] = cos_c[b]

    if one_alpha:
        t_sa[:] = sin_a[0]
        t_ca[:] = cos_a[0]
    # The inner sub-bin edges of each (inclination, sector) side by side.
    n_q = inner_edges.shape[1]
    edges = np.empty((n_q, max(k_sub - 1, 1)))
    for q in range(n_q):
        for m in range(k_sub - 1):
            edges[q, m] = inner_edges[m, q]

    k = 0  # next output row
    i0 = 0  # the chunk's first droplet number in the call
    e = 0  # the walk over (event, sector)
    s = 0
    left = counts[0, 0] if n_events > 0 else 0
    nth_e = 0  # droplets of event e walked so far
    shift_event = -1  # the last event that lost a droplet, and how many it lost so far
    shift = 0
    total = 0
    for x in counts.ravel():
        total += x
    while i0 < total:
        n = min(cap, total - i0)
        # 1. Uniforms (a sweep of their own: a droplet's words are independent of the walk,
        # so many droplets' multiplications overlap), then the walk, sub-bin, azimuth, rows.
        for j in range(n):
            c = np.uint64(i0 + j)
            w0 = _word(key, c + c)
            w1 = _word(key, c + c + _ONE_U64)
            u0s[j] = _high(w0)
            u2[j] = _low(w0)
            u1[j] = _high(w1)
            u3[j] = _low(w1)
        for j in range(n):
            while left == 0:
                s += 1
                if s == n_sectors:
                    s = 0
                    e += 1
                    nth_e = 0
                left = counts[e, s]
            left -= 1
            nth[j] = nth_e
            nth_e += 1
            ev[j] = e
            qs[j] = s
        # (the walk alone above: its branches at each sector's end no longer flush the rest)
        for j in range(n):
            e = ev[j]
            s = qs[j]
            ui = 0 if inv.size == 0 else inv[e]
            q = ui * n_sectors + s
            u0 = u0s[j]
            # Sub-bin by the inverse of the sector's sub-bin CDF; where u0 falls inside the
            # sub-bin's share of it places the azimuth inside the sub-bin.
            sub = 0
            for m in range(k_sub - 1):
                sub += u0 >= edges[q, m]
            b = s * k_sub + sub
            g = ui * n_bins + b
            r = (u0 - rows[g, _R_CDF_LO]) * rows[g, _R_INV_WEIGHT]
            if r > _ONE_BELOW:
                r = _ONE_BELOW
            dl = (r - 0.5) * subbin_rad
            delta[j] = dl
            phi[j] = rows[g, _R_CENTRE] + dl
            t_sc[j] = rows[g, _R_SIN_C]
            t_cc[j] = rows[g, _R_COS_C]
            bb[j] = b
            t_mu_v[j] = rows[g, _R_MU_V]
            t_sigma_v[j] = rows[g, _R_SIGMA_V]
            t_mu_t[j] = rows[g, _R_MU_T]
            t_sigma_t[j] = rows[g, _R_SIGMA_T]
            t_shape[j] = rows[g, _R_SHAPE]
            t_inv_shape[j] = rows[g, _R_INV_SHAPE]
            if not one_alpha:  # (else filled once, below the tables)
                t_sa[j] = sin_a[e]
                t_ca[j] = cos_a[e]
        # 2. Speed, radius, elevation, velocity, the into-surface test.
        _transform_chunk(
            n,
            gumbel,
            u1,
            u2,
            u3,
            t_mu_v,
            t_sigma_v,
            t_mu_t,
            t_sigma_t,
            t_shape,
            t_inv_shape,
            t_sa,
            t_ca,
            delta,
            t_sc,
            t_cc,
            speed,
            theta,
            v0,
            v1,
            v2,
            radius_factor,
            facing,
        )
        # 3a. The rare redraws (a speed <= 0, a direction into the surface), in place.
        n_drop = 0
        for j in range(n):
            if speed[j] > 0.0 and facing[j] > 0.0:
                continue
            c = np.uint64(i0 + j)
            v_mm_s = speed[j]
            ph, th = phi[j], theta[j]
            if v_mm_s <= 0.0:
                v_mm_s = positive_normal(_high(_word(key_speed, c)), t_mu_v[j], t_sigma_v[j])
            sa, ca = t_sa[j], t_ca[j]
            sp, cp = sincos(ph)
            st, ct = sincos(th * _DEG)
            keep = facing[j] > 0.0
            if not keep:
                b = bb[j]
                for rr in range(max_resample):
                    wr = _word(key_redraw, c * n_resample + np.uint64(rr))
                    ph2 = centre_rad[b] + subbin_rad * (_high(wr) - 0.5)
                    th2 = gev_quantile(_low(wr), t_mu_t[j], t_sigma_t[j], t_shape[j])
                    sp2, cp2 = sincos(ph2)
                    st2, ct2 = sincos(th2 * _DEG)
                    if sa * ct2 * cp2 + ca * st2 > 0.0:
                        ph, th, sp, cp, st, ct = ph2, th2, sp2, cp2, st2, ct2
                        keep = True
                        break
            if not keep:
                dropped[j] = True
                n_drop += 1
                continue
            v = v_mm_s * 1.0e-3
            horiz = v * ct
            speed[j] = v_mm_s
            phi[j] = ph
            theta[j] = th
            v0[j] = horiz * cp
            v1[j] = horiz * sp
            v2[j] = v * st
        # 3b. The outputs: straight copies (vectorised) when the chunk dropped none.
        if n_drop == 0:
            # views of the chunk's rows, indexed by the loop counter (which LLVM knows is not
            # negative: no index wrap-around per store)
            o_event = event_out[k : k + n]
            o_droplet = droplet_out[k : k + n]
            o_phi = phi_deg_out[k : k + n]
            o_theta = theta_out[k : k + n]
            o_speed = speed_out[k : k + n]
            o_vl = vl_out[k : k + n]
            o_radius = radius_out[k : k + n]
            for j in range(n):
                ej = ev[j]
                o_event[j] = ej
                o_droplet[j] = nth[j] - (shift if ej == shift_event else 0)
                pd = phi[j] * _RAD_TO_DEG
                o_phi[j] = pd + 360.0 if pd <= -180.0 else pd  # (-180, 180]
                o_theta[j] = theta[j]
                o_speed[j] = speed[j] * 1.0e-3
                o_vl[j, 0] = v0[j]
                o_vl[j, 1] = v1[j]
                o_vl[j, 2] = v2[j]
                o_radius[j] = radius_factor[j] * (a0_one if one_a0 else drop_radius_m[ej] * _MEDIAN_RATIO)
            if rotate:
                o_vw = vw_out[k : k + n]
                for j in range(n):
                    ej = ev[j]
                    for cc in range(3):
                        fc = frame[cc]
                        o_vw[j, cc] = v0[j] * fc[0, ej] + v1[j] * fc[1, ej] + v2[j] * fc[2, ej]
            k += n
        else:
            for j in range(n):
                ej = ev[j]
                if dropped[j]:
                    dropped[j] = False
                    if ej != shift_event:
                        shift_event = ej
                        shift = 0
                    shift += 1
                    continue
                event_out[k] = ej
                droplet_out[k] = nth[j] - (shift if ej == shift_event else 0)
                pd = phi[j] * _RAD_TO_DEG
                phi_deg_out[k] = pd + 360.0 if pd <= -180.0 else pd
                theta_out[k] = theta[j]
                speed_out[k] = speed[j] * 1.0e-3
                vl_out[k, 0] = v0[j]
                vl_out[k, 1] = v1[j]
                vl_out[k, 2] = v2[j]
                if rotate:
                    for cc in range(3):
                        fc = frame[cc]
                        vw_out[k, cc] = v0[j] * fc[0, ej] + v1[j] * fc[1, ej] + v2[j] * fc[2, ej]
                radius_out[k] = radius_factor[j] * (a0_one if one_a0 else drop_radius_m[ej] * _MEDIAN_RATIO)
                k += 1
        i0 += n
    return k
