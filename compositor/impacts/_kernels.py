"""Compiled droplet paths: the landing search, and the positions over an exposure with their
view and surface tests (numba; issue 17).

:func:`landing_ages` is ``_ballistics.landing_age_s`` (drag-free) one droplet at a time: the
same coarse steps and bisection with the same tests, so the same landing ages, without the
reference's chunked (steps, droplets) arrays.

:meth:`SplashSimulator.droplets_for_exposure` needs, for every droplet born in the frames
that can still be flying, its position at the ``S`` sub-frame times, whether it exists there
(born, not landed, in view, not behind the surface in the coarse landing step it lands in)
and, for the droplets that exist at some time, float32 positions with NaN where they do not.
The numpy reference (``_exposure.exposure_positions_numpy``) builds that from (S, N)
arrays: ages, alive masks, ``ballistic_state``, ``outside_view``, ``surface_relation`` on the
last coarse step. :func:`exposure_positions` does the same per droplet in one fused loop with
no (S, N) temporaries, for drag-free droplets (exact parabolas; the drag integration stays on
the reference path). The arithmetic is the reference's, operation for operation, so the
positions and every existence decision are the same floats.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit


@njit
def _in_view(pz, col, row, width, height):
    """``_ballistics._project``'s in-view test."""
    return pz > 0 and col >= 0 and col < width and row >= 0 and row < height


@njit
def _behind(pz, xn, yn, col, row, width, table, grazing_cos):
    """``_ballistics.surface_relation``'s behind test of an in-view point."""
    flat = np.int64(row) * width + np.int64(col)
    nx = np.float64(table[flat, 0])
    ny = np.float64(table[flat, 1])
    nz = np.float64(table[flat, 2])
    n_dot_r = nx * xn + ny * yn + nz
    plane_z = np.float64(table[flat, 3]) / n_dot_r
    cos_ray = abs(n_dot_r) / math.sqrt(xn * xn + yn * yn + 1.0)
    if math.isfinite(plane_z) and cos_ray > grazing_cos and plane_z > 0:
        surface_z = plane_z
    else:
        surface_z = np.float64(table[flat, 4])
    return pz > surface_z  # NaN (sky) compares False


@njit
def _exists_at(px, py, pz, age, landing, window, fx, fy, cx, cy, width, height, table, grazing_cos):
    """The reference's ``outside_view`` and last-step ``surface_relation`` at one point."""
    inv_z = 1.0 / pz
    xn = px * inv_z
    yn = py * inv_z
    col = fx * xn + cx
    row = fy * yn + cy
    if not _in_view(pz, col, row, width, height):
        return False
    if age >= landing - window:
        if _behind(pz, xn, yn, col, row, width, table, grazing_cos):
            return False
    return True


@njit
def _stopped(p0, v0, half_g, i, age, fx, fy, cx, cy, width, height, table, grazing_cos):
    """``behind | outside`` of droplet ``i`` at ``age`` (the landing search's test)."""
    t = max(age, 0.0)
    px = p0[i, 0] + t * (v0[i, 0] + half_g[0] * t)
    py = p0[i, 1] + t * (v0[i, 1] + half_g[1] * t)
    pz = p0[i, 2] + t * (v0[i, 2] + half_g[2] * t)
    inv_z = 1.0 / pz
    xn = px * inv_z
    yn = py * inv_z
    col = fx * xn + cx
    row = fy * yn + cy
    if not _in_view(pz, col, row, width, height):
        return True
    return _behind(pz, xn, yn, col, row, width, table, grazing_cos)


@njit
def landing_ages(
    origin,
    velocity,
    gvec,
    max_age_s,
    n_grid,
    step_s,
    coarse,
    fx,
    fy,
    cx,
    cy,
    width,
    height,
    table,
    grazing_cos,
):
    """``_ballistics.landing_age_s`` for drag-free droplets, one droplet at a time.

    The same search: ages ``j step_s`` at ``j = coarse, 2 coarse, ...`` (the last one
    ``n_grid``) until the droplet is behind the surface or out of view, then bisection on
    the fine grid inside that coarse step.

    Parameters
    ----------
    origin, velocity : (N, 3) float64
    gvec : (3,) float64
        Gravity, camera frame [m/s^2].
    max_age_s : float
    n_grid : int
        ``ceil(max_age_s / step_s)``.
    step_s : float
        ``LANDING_STEP_S``.
    coarse : int
        ``LANDING_COARSE_STEPS``.
    fx, fy, cx, cy, width, height, table, grazing_cos :
        As :func:`exposure_positions`.

    Returns
    -------
    (N,) float64
        Landing age [s], at most ``max_age_s``.
    """
    n = origin.shape[0]
    out = np.empty(n)
    half_g = np.empty(3)
    for c in range(3):
        half_g[c] = 0.5 * gvec[c]
    for i in range(n):
        out[i] = max_age_s
        hi = -1
        m = 1
        while True:
            j = min(m * coarse, n_grid)
            if _stopped(
                origin, velocity, half_g, i, j * step_s, fx, fy, cx, cy, width, height, table, grazing_cos
            ):
                hi = j
                break
            if m * coarse >= n_grid:
                break
            m += 1
        if hi <= 0:
            continue
        lo = max(hi - coarse, 0)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if _stopped(
                origin, velocity, half_g, i, mid * step_s, fx, fy, cx, cy, width, height, table, grazing_cos
            ):
                hi = mid
            else:
                lo = mid
        out[i] = min(hi * step_s, max_age_s)
    return out


@njit
def exposure_positions(
    times_s,
    birth_s,
    landing_age_s,
    weight,
    origin,
    velocity,
    gvec,
    window_s,
    fx,
    fy,
    cx,
    cy,
    width,
    height,
    table,
    grazing_cos,
):
    """Drawn droplets of one birth frame over the exposure (drag-free).

    Parameters
    ----------
    times_s : (S,) float64
        Sub-frame times [s].
    birth_s, landing_age_s, weight : (N,) float64
        Birth time [s], age at landing [s] and level-of-detail weight of each droplet.
    origin, velocity : (N, 3) float64
        Launch point [m] and velocity [m/s], camera frame.
    gvec : (3,) float64
        Gravity [m/s^2], camera frame.
    window_s : float
        Length of the landing search's coarse step: only sub-frames at ages within it of the
        landing age are tested against the surface (see ``droplets_for_exposure``).
    fx, fy, cx, cy : float
        Intrinsics [px].
    width, height : int
        Image size [px].
    table : (H * W, 5) float32
        Per-pixel (n_x, n_y, n_z, n . P, depth) (``_ballistics._surface_table``).
    grazing_cos : float
        Below this cosine between ray and normal the pixel's depth is used, not its plane.

    Returns
    -------
    sel : (K,) int64
        Droplets alive at some sub-frame time with weight > 0, ascending.
    positions : (S, K, 3) float32
        Their positions, NaN where they do not exist.
    """
    n_times = times_s.size
    n = birth_s.size
    keep = np.zeros(n, np.bool_)
    n_sel = 0
    for i in range(n):
        if not weight[i] > 0:
            continue
        for s in range(n_times):
            age = times_s[s] - birth_s[i]
            if age >= 0 and age < landing_age_s[i]:
                keep[i] = True
                n_sel += 1
                break
    sel = np.empty(n_sel, np.int64)
    pos = np.empty((n_times, n_sel, 3), np.float32)
    k = 0
    half_g0 = 0.5 * gvec[0]
    half_g1 = 0.5 * gvec[1]
    half_g2 = 0.5 * gvec[2]
    for i in range(n):
        if not keep[i]:
            continue
        sel[k] = i
        for s in range(n_times):
            age = times_s[s] - birth_s[i]
            t = max(age, 0.0)
            px = origin[i, 0] + t * (velocity[i, 0] + half_g0 * t)
            py = origin[i, 1] + t * (velocity[i, 1] + half_g1 * t)
            pz = origin[i, 2] + t * (velocity[i, 2] + half_g2 * t)
            ok = age >= 0 and age < landing_age_s[i]
            if ok:
                ok = _exists_at(
                    px,
                    py,
                    pz,
                    age,
                    landing_age_s[i],
                    window_s,
                    fx,
                    fy,
                    cx,
                    cy,
                    width,
                    height,
                    table,
                    grazing_cos,
                )
            if ok:
                pos[s, k, 0] = px
                pos[s, k, 1] = py
                pos[s, k, 2] = pz
            else:
                pos[s, k, 0] = np.nan
                pos[s, k, 1] = np.nan
                pos[s, k, 2] = np.nan
        k += 1
    return sel, pos
