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

from .._numba import njit, njit_inline


@njit_inline
def _in_view(pz, col, row, width, height):
    """``_ballistics._project``'s in-view test."""
    return pz > 0 and col >= 0 and col < width and row >= 0 and row < height


@njit_inline
def _behind(pz, xn, yn, col, row, width, table, grazing_cos):
    """``_ballistics.surface_relation``'s behind test of an in-view point.

    The reference compares ``pz`` with the pixel's plane depth where the plane is usable
    (finite, in front, not grazing), else with the pixel's depth. Where both comparisons
    agree, which one is used does not matter, so the grazing test (a square root and a
    division on the search's dependency chain) is only made where they differ: a droplet
    within a pixel's plane-to-depth difference of the surface. The same answers; the landing
    search 10 % faster (docs/performance.md). NaN (sky) compares False.
    """
    flat = np.int64(row) * width + np.int64(col)
    nx = np.float64(table[flat, 0])
    ny = np.float64(table[flat, 1])
    nz = np.float64(table[flat, 2])
    n_dot_r = nx * xn + ny * yn + nz
    plane_z = np.float64(table[flat, 3]) / n_dot_r
    behind_plane = pz > plane_z
    behind_depth = pz > np.float64(table[flat, 4])
    if behind_plane == behind_depth:
        return behind_plane
    cos_ray = abs(n_dot_r) / math.sqrt(xn * xn + yn * yn + 1.0)
    if math.isfinite(plane_z) and cos_ray > grazing_cos and plane_z > 0:
        return behind_plane
    return behind_depth


@njit_inline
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


@njit_inline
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


@njit
def _slab_reflectance(cos_i, n1, n2):
    """``_crowns.sheet_reflectance`` of one triangle: 2 R / (1 + R), R the unpolarised
    Fresnel reflectance (``optics.dielectric.fresnel_unpolarised``) at ``cos_i``."""
    ci = min(max(cos_i, 0.0), 1.0)
    sin_t2 = (n1 / n2) ** 2 * (1.0 - ci * ci)
    if sin_t2 >= 1.0:
        r = 1.0
    else:
        ct = math.sqrt(max(1.0 - sin_t2, 0.0))
        rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
        rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
        r = 0.5 * (rs * rs + rp * rp)
    return 2.0 * r / (1.0 + r)


@njit
def crown_sheets(
    template, centre, normal, axis_x, height_m, radius_m, subframe, rotation, translation, index
):
    """Crown triangles and their sheet opacity in one pass (``_crowns.crown_triangles`` then
    the optional sub-frame camera transform then ``_crowns.sheet_reflectance``).

    Parameters
    ----------
    template : (T, 3, 3) float64
        The unit crown (``_crowns._TEMPLATE``).
    centre, normal, axis_x : (C, 3) float64
        Impact points, normals (any length), local x axes (unit, perpendicular to the normal).
    height_m, radius_m : (C,) float64
    subframe : (C,) int64
        Sub-frame of each crown (indexes ``rotation`` and ``translation``).
    rotation : (S, 3, 3) float64, translation : (S, 3) float64
        Camera-from-simulation transform of each sub-frame; ``S = 0``: none (static camera).
    index : float
        Refractive index of the sheet.

    Returns
    -------
    vertices : (C * T, 3, 3) float32
    opacity : (C * T,) float32
    """
    c_n = centre.shape[0]
    t_n = template.shape[0]
    vertices = np.empty((c_n * t_n, 3, 3), np.float32)
    opacity = np.empty(c_n * t_n, np.float32)
    moved = rotation.shape[0] > 0
    v = np.empty((3, 3))
    for c in range(c_n):
        ln = math.sqrt(normal[c, 0] ** 2 + normal[c, 1] ** 2 + normal[c, 2] ** 2)
        n0, n1, n2 = normal[c, 0] / ln, normal[c, 1] / ln, normal[c, 2] / ln
        x0, x1, x2 = axis_x[c, 0], axis_x[c, 1], axis_x[c, 2]
        y0 = n1 * x2 - n2 * x1
        y1 = n2 * x0 - n0 * x2
        y2 = n0 * x1 - n1 * x0
        r = radius_m[c]
        h = height_m[c]
        s = subframe[c]
        for t in range(t_n):
            for j in range(3):
                lx = template[t, j, 0] * r
                ly = template[t, j, 1] * r
                lz = template[t, j, 2] * h
                p0 = centre[c, 0] + lx * x0 + ly * y0 + lz * n0
                p1 = centre[c, 1] + lx * x1 + ly * y1 + lz * n1
                p2 = centre[c, 2] + lx * x2 + ly * y2 + lz * n2
                if moved:
                    q0 = rotation[s, 0, 0] * p0 + rotation[s, 0, 1] * p1 + rotation[s, 0, 2] * p2
                    q1 = rotation[s, 1, 0] * p0 + rotation[s, 1, 1] * p1 + rotation[s, 1, 2] * p2
                    q2 = rotation[s, 2, 0] * p0 + rotation[s, 2, 1] * p1 + rotation[s, 2, 2] * p2
                    p0 = q0 + translation[s, 0]
                    p1 = q1 + translation[s, 1]
                    p2 = q2 + translation[s, 2]
                v[j, 0] = p0
                v[j, 1] = p1
                v[j, 2] = p2
            k = c * t_n + t
            for j in range(3):
                for i in range(3):
                    vertices[k, j, i] = v[j, i]
            e10, e11, e12 = v[1, 0] - v[0, 0], v[1, 1] - v[0, 1], v[1, 2] - v[0, 2]
            e20, e21, e22 = v[2, 0] - v[0, 0], v[2, 1] - v[0, 1], v[2, 2] - v[0, 2]
            m0 = e11 * e22 - e12 * e21
            m1 = e12 * e20 - e10 * e22
            m2 = e10 * e21 - e11 * e20
            g0 = (v[0, 0] + v[1, 0] + v[2, 0]) / 3.0
            g1 = (v[0, 1] + v[1, 1] + v[2, 1]) / 3.0
            g2 = (v[0, 2] + v[1, 2] + v[2, 2]) / 3.0
            norm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2) * math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if norm > 0:
                opacity[k] = _slab_reflectance(abs(m0 * g0 + m1 * g1 + m2 * g2) / norm, 1.0, index)
            else:
                opacity[k] = 0.0
    return vertices, opacity
