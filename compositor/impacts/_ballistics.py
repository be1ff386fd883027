"""Droplet flight: ballistic paths under gravity (optionally quadratic drag and wind drift) and the
test of when a droplet lands back on the depth surface or leaves the view (docs/design.md §3, §4).

Pure numpy. Gravity g acts along -up. A droplet's state is a pure function of its launch state
and its age, so a droplet born in an earlier frame is regenerated exactly in any later one.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict

import numpy as np

from .._constants import AIR_DENSITY_KG_M3, GRAVITY_M_S2, WATER_DENSITY_KG_M3
from ..scene.camera import Intrinsics
from ..scene.geometry import SURFACE_TABLE_BAND_ROWS, surface_table_rows

#: Drag coefficient of a sphere at the droplets' Reynolds numbers (~10^2-10^3), the plateau of the
#: standard drag curve (e.g. White, "Fluid Mechanics", Fig. 7.16: C_d ~ 0.4-0.5 for 10^3 < Re < 10^5).
SPHERE_DRAG_COEFFICIENT: float = 0.47

#: Time step of the drag integration [s]. Droplets move at <~ 5 m/s, so a step moves <~ 5 mm.
DRAG_STEP_S: float = 1.0e-3

#: Age resolution of the landing search [s]: a droplet's landing age is a multiple of this at
#: which it is behind the surface or outside the view. Fixed (not tied to the frame rate or the
#: sub-frames) so every frame finds the same landing age for the same droplet.
LANDING_STEP_S: float = 1.0e-3

#: The search first steps by this many fine steps (8 ms: a 3 m/s droplet moves 24 mm), then
#: bisects inside the coarse step where the droplet first stops. Obstacles a droplet crosses in
#: less than a coarse step (thinner than ~2 cm seen edge-on) can be missed.
LANDING_COARSE_STEPS: int = 8

#: |cos| between a pixel ray and the surface below which the tangent-plane depth is unreliable
#: (grazing surface) and the pixel's own depth is used instead.
_GRAZING_COS: float = 0.05

#: The drag-free landing search through the compiled kernel (:func:`._kernels.landing_ages`,
#: the same search droplet by droplet); False takes the numpy search below (the tests compare
#: the two).
LANDING_KERNEL: bool = True


def drag_constant_per_m(radius_m: np.ndarray) -> np.ndarray:
    """k in dv/dt = -k |v_rel| v_rel for a water sphere in air [1/m].

    k = 3 rho_air C_d / (8 rho_water a): drag 1/2 rho_air C_d pi a^2 |v|^2 over mass 4/3 pi a^3 rho_w.
    """
    a = np.asarray(radius_m, np.float64)
    return 3.0 * AIR_DENSITY_KG_M3 * SPHERE_DRAG_COEFFICIENT / (8.0 * WATER_DENSITY_KG_M3 * a)


def drop_speed_after_fall_m_s(fall_height_m, terminal_speed_m_s) -> np.ndarray:
    """Speed of a drop falling from rest through ``fall_height_m`` under quadratic drag [m/s].

    With dv/dt = g (1 - v^2 / V_T^2) the speed after a fall h is V_T sqrt(1 - exp(-2 g h / V_T^2)):
    ~ sqrt(2 g h) for short falls, the terminal speed V_T for long ones.

    Parameters
    ----------
    fall_height_m : float or ndarray
        Fall height [m], >= 0.
    terminal_speed_m_s : float or ndarray
        Terminal speed of the drop [m/s], > 0.
    """
    h = np.asarray(fall_height_m, np.float64)
    vt = np.asarray(terminal_speed_m_s, np.float64)
    return vt * np.sqrt(-np.expm1(-2.0 * GRAVITY_M_S2 * h / (vt * vt)))


def ballistic_state(
    origin_cam_m: np.ndarray,
    velocity_m_s: np.ndarray,
    age_s: np.ndarray,
    up_cam: np.ndarray,
    *,
    drag_per_m: np.ndarray | None = None,
    wind_m_s: np.ndarray | None = None,
    with_velocity: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Position and velocity of droplets at given ages.

    Parameters
    ----------
    origin_cam_m : (N, 3) ndarray
        Launch points [m], camera frame.
    velocity_m_s : (N, 3) ndarray
        Launch velocities [m/s].
    age_s : (S, N) ndarray
        Ages at which to evaluate [s]; negative ages are evaluated as 0 (callers mask them).
    up_cam : (3,) ndarray
        Unit world up; gravity is -g up.
    drag_per_m : (N,) ndarray, optional
        Quadratic drag constant k (see :func:`drag_constant_per_m`); None = no drag (exact
        parabolas). With drag the motion is integrated with the midpoint rule at
        :data:`DRAG_STEP_S` from the launch and interpolated linearly between steps.
    wind_m_s : (3,) ndarray, optional
        Air velocity the drag acts relative to (wind drift); default still air.
    with_velocity : bool
        False skips the velocities of drag-free droplets (returned as None).

    Returns
    -------
    positions : (S, N, 3) float64
    velocities : (S, N, 3) float64, or None (``with_velocity=False`` without drag)
    """
    p0 = np.asarray(origin_cam_m, np.float64)
    v0 = np.asarray(velocity_m_s, np.float64)
    age = np.maximum(np.asarray(age_s, np.float64), 0.0)
    gvec = -GRAVITY_M_S2 * np.asarray(up_cam, np.float64)
    if drag_per_m is None:
        t = age[..., None]
        pos = p0[None] + t * (v0[None] + (0.5 * gvec) * t)
        return pos, (v0[None] + gvec * t) if with_velocity else None
    k = np.asarray(drag_per_m, np.float64)[:, None]
    air = np.zeros(3) if wind_m_s is None else np.asarray(wind_m_s, np.float64)
    s, n = age.shape
    step = age / DRAG_STEP_S
    lo = np.floor(step).astype(np.int64)
    frac = (step - lo).reshape(-1)
    flat_lo = lo.reshape(-1)
    order = np.argsort(flat_lo, kind="stable")
    n_steps = int(flat_lo.max(initial=0))
    bounds = np.searchsorted(flat_lo[order], np.arange(n_steps + 2))
    pos_out = np.empty((s * n, 3))
    vel_out = np.empty((s * n, 3))
    p, v = p0.copy(), v0.copy()
    for i in range(n_steps + 1):
        p_next, v_next = _midpoint_step(p, v, k, gvec, air)
        a, b = bounds[i], bounds[i + 1]
        if b > a:
            ent = order[a:b]
            ni = ent % n
            f = frac[ent][:, None]
            pos_out[ent] = (1.0 - f) * p[ni] + f * p_next[ni]
            vel_out[ent] = (1.0 - f) * v[ni] + f * v_next[ni]
        p, v = p_next, v_next
    return pos_out.reshape(s, n, 3), vel_out.reshape(s, n, 3)


def _midpoint_step(p, v, k, gvec, air):
    """One midpoint (RK2) step of dv/dt = g - k |v - air| (v - air), dp/dt = v."""

    def accel(vel):
        rel = vel - air
        return gvec - k * np.linalg.norm(rel, axis=-1, keepdims=True) * rel

    v_half = v + 0.5 * DRAG_STEP_S * accel(v)
    return p + DRAG_STEP_S * v_half, v + DRAG_STEP_S * accel(v_half)


def surface_relation(points_cam_m: np.ndarray, geometry) -> tuple[np.ndarray, np.ndarray]:
    """Whether points are behind the depth surface, and whether they are outside the view.

    A point is behind when its planar z exceeds the surface depth along its own pixel ray: the
    local tangent plane of the pixel it projects to (smooth across pixels), or the pixel's depth
    where the pixel has no reliable normal or the surface is seen at grazing incidence. Pixels
    with no surface (sky) hide nothing.

    Parameters
    ----------
    points_cam_m : (..., 3) ndarray
    geometry : SceneGeometry

    Returns
    -------
    behind : (...) bool ndarray
    outside : (...) bool ndarray
        Projects outside the image or is not in front of the camera.
    """
    p = np.asarray(points_cam_m, np.float64)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    z = p[:, 2]
    w = geometry.depth_m.shape[1]
    xn, yn, col_f, row_f, inside = _project(p, geometry)
    idx = np.flatnonzero(inside)
    behind = np.zeros(p.shape[0], bool)
    if idx.size:
        flat = row_f[idx].astype(np.int64) * w + col_f[idx].astype(np.int64)
        rows = _surface_table(geometry)[flat]  # one gather of a 40-byte row per point
        xi, yi, zi = xn[idx], yn[idx], z[idx]
        nx, ny, nz, n_dot_p, depth = rows.T
        with np.errstate(invalid="ignore", divide="ignore"):
            n_dot_r = nx * xi + ny * yi + nz
            plane_z = n_dot_p / n_dot_r
            cos_ray = np.abs(n_dot_r) / np.sqrt(xi * xi + yi * yi + 1.0)
            use_plane = np.isfinite(plane_z) & (cos_ray > _GRAZING_COS) & (plane_z > 0)
            surface_z = np.where(use_plane, plane_z, depth)
            behind[idx] = zi > surface_z  # NaN (sky) compares False
    return behind.reshape(shape), ~inside.reshape(shape)


def outside_view(points_cam_m: np.ndarray, geometry) -> np.ndarray:
    """Whether points project outside the image or are not in front of the camera.

    The second result of :func:`surface_relation` without its surface test (no per-pixel
    lookup), for many points.

    Parameters
    ----------
    points_cam_m : (..., 3) ndarray
    geometry : SceneGeometry

    Returns
    -------
    (...) bool ndarray
    """
    p = np.asarray(points_cam_m, np.float64)
    return ~_project(p.reshape(-1, 3), geometry)[4].reshape(p.shape[:-1])


def _project(p: np.ndarray, geometry):
    """Normalised coordinates, pixel coordinates and in-view flag of (N, 3) points."""
    intr: Intrinsics = geometry.intrinsics
    h, w = geometry.depth_m.shape
    z = p[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_z = 1.0 / z
        xn = p[:, 0] * inv_z
        yn = p[:, 1] * inv_z
        col_f = intr.fx * xn + intr.cx
        row_f = intr.fy * yn + intr.cy
        inside = (z > 0) & (col_f >= 0) & (col_f < w) & (row_f >= 0) & (row_f < h)
    return xn, yn, col_f, row_f, inside


def _surface_table(geometry) -> np.ndarray:
    """Per-pixel rows (n_x, n_y, n_z, n . P, depth), (H*W, 5) float32
    (:func:`compositor.scene.geometry.surface_table_rows`).

    A geometry's own ``surface_table`` (what ``build_scene_geometry`` makes); else built once
    per geometry under a lock (the first frame's two birth threads both ask for it at once),
    in bands of ``_TABLE_BAND_ROWS`` rows, and cached on the geometry's id.
    """
    own = getattr(geometry, "surface_table", None)
    if own is not None:
        return own
    key = id(geometry)
    with _TABLE_LOCK:
        cached = _TABLE_CACHE.get(key)
        if cached is not None and cached[0] is geometry:
            _TABLE_CACHE.move_to_end(key)
            return cached[1]
        # a SceneGeometry computes its points on request (SceneGeometry.points_at): one band
        # at a time; any other object with the attributes (the tests') gives them as an array
        points_at = getattr(geometry, "points_at", None)
        if points_at is not None:
            points_of = lambda a, b: points_at(np.arange(a, b))  # noqa: E731
        else:
            points = geometry.points_cam_m.reshape(-1, 3)
            points_of = lambda a, b: points[a:b]  # noqa: E731
        table = surface_table_rows(
            geometry.normals_cam.reshape(-1, 3), points_of, geometry.depth_m.reshape(-1), _TABLE_BAND_ROWS
        )
        _TABLE_CACHE[key] = (geometry, table)
        while len(_TABLE_CACHE) > _TABLE_CACHE_SIZE:
            _TABLE_CACHE.popitem(last=False)
        return table


_TABLE_CACHE: OrderedDict[int, tuple[object, np.ndarray]] = OrderedDict()
#: Geometries whose tables are kept, least recently used dropped first, for geometries that
#: carry no ``surface_table`` of their own (a ``SceneGeometry`` from ``build_scene_geometry``
#: does, and never enters this cache). Each entry holds its geometry alive too, so it keeps
#: as few as the simulator's birth views need (``_simulator._VIEW_CACHE_SIZE``); it used to
#: keep up to 9 and then drop all (~1 GB of a 1080p depth sequence's peak before geometries
#: held their own tables).
_TABLE_CACHE_SIZE = 4
_TABLE_LOCK = threading.Lock()
#: Rows of :func:`_surface_table` computed at a time (64k rows: 1.5 MB per float64 (N, 3) temporary).
_TABLE_BAND_ROWS = SURFACE_TABLE_BAND_ROWS


def landing_age_s(
    origin_cam_m: np.ndarray,
    velocity_m_s: np.ndarray,
    geometry,
    max_age_s: float,
    *,
    drag_per_m: np.ndarray | None = None,
    wind_m_s: np.ndarray | None = None,
    chunk_steps: int = 8,
) -> np.ndarray:
    """Age at which each droplet stops: lands behind the surface, leaves the view, or max age.

    Searched on the fixed grid of ages ``j * LANDING_STEP_S`` (coarse steps of
    ``LANDING_COARSE_STEPS``, then bisection; with drag every fine step); a droplet lives for
    ages ``[0, landing_age)``.

    Parameters
    ----------
    origin_cam_m, velocity_m_s : (N, 3) ndarray
    geometry : SceneGeometry
    max_age_s : float
    drag_per_m, wind_m_s : see :func:`ballistic_state`.

    Returns
    -------
    (N,) float64
        Landing age [s], at most ``max_age_s``.
    """
    p0 = np.asarray(origin_cam_m, np.float64)
    v0 = np.asarray(velocity_m_s, np.float64)
    n = p0.shape[0]
    result = np.full(n, float(max_age_s))
    n_grid = int(math.ceil(max_age_s / LANDING_STEP_S))
    if drag_per_m is not None:
        return _landing_age_drag(p0, v0, geometry, max_age_s, n_grid, drag_per_m, wind_m_s)
    if LANDING_KERNEL and n:
        from . import _kernels

        intr = geometry.intrinsics
        h, w = geometry.depth_m.shape
        return _kernels.landing_ages(
            np.ascontiguousarray(p0),
            np.ascontiguousarray(v0),
            -GRAVITY_M_S2 * np.asarray(geometry.up_cam, np.float64),
            float(max_age_s),
            n_grid,
            float(LANDING_STEP_S),
            int(LANDING_COARSE_STEPS),
            float(intr.fx),
            float(intr.fy),
            float(intr.cx),
            float(intr.cy),
            int(w),
            int(h),
            _surface_table(geometry),
            float(_GRAZING_COS),
        )
    # Coarse search on multiples of LANDING_COARSE_STEPS fine steps, then bisection down to
    # one fine step inside the coarse step where the droplet first stops.
    coarse = LANDING_COARSE_STEPS
    pending = np.arange(n)
    j0 = coarse
    lo_j = np.zeros(n, np.int64)
    hi_j = np.full(n, -1, np.int64)
    while pending.size and j0 - coarse < n_grid:
        js = np.arange(j0, j0 + coarse * chunk_steps, coarse)
        js = np.minimum(js, n_grid)
        ages = (js * LANDING_STEP_S)[:, None]
        pos, _ = ballistic_state(
            p0[pending],
            v0[pending],
            np.broadcast_to(ages, (js.size, pending.size)),
            geometry.up_cam,
            with_velocity=False,
        )
        behind, outside = surface_relation(pos, geometry)
        stop = behind | outside
        hit = stop.any(axis=0)
        first = np.argmax(stop, axis=0)
        done = pending[hit]
        hi_j[done] = js[first[hit]]
        lo_j[done] = np.maximum(js[first[hit]] - coarse, 0)
        pending = pending[~hit]
        j0 += coarse * chunk_steps
    found = np.flatnonzero(hi_j > 0)
    lo, hi = lo_j[found], hi_j[found]
    while found.size and np.any(hi - lo > 1):
        mid = (lo + hi) // 2
        pos, _ = ballistic_state(
            p0[found], v0[found], (mid * LANDING_STEP_S)[None, :], geometry.up_cam, with_velocity=False
        )
        behind, outside = surface_relation(pos, geometry)
        stop = (behind | outside)[0] & (mid > lo)
        hi = np.where(stop, mid, hi)
        lo = np.where(stop | (mid <= lo), lo, mid)
    result[found] = np.minimum(hi * LANDING_STEP_S, max_age_s)
    return result


def _landing_age_drag(p0, v0, geometry, max_age_s, n_grid, drag_per_m, wind_m_s) -> np.ndarray:
    """Landing search with drag: one integration pass (LANDING_STEP_S = DRAG_STEP_S), checked every
    coarse step; for droplets found stopped, the buffered fine steps give the first stop."""
    if not math.isclose(LANDING_STEP_S, DRAG_STEP_S):
        raise AssertionError("the drag landing search assumes LANDING_STEP_S == DRAG_STEP_S")
    n = p0.shape[0]
    result = np.full(n, float(max_age_s))
    gvec = -GRAVITY_M_S2 * np.asarray(geometry.up_cam, np.float64)
    air = np.zeros(3) if wind_m_s is None else np.asarray(wind_m_s, np.float64)
    k_all = np.asarray(drag_per_m, np.float64)[:, None]
    active = np.arange(n)
    p, v, k = p0.copy(), v0.copy(), k_all.copy()
    coarse = LANDING_COARSE_STEPS
    buffer = []
    for j in range(1, n_grid + 1):
        p, v = _midpoint_step(p, v, k, gvec, air)
        buffer.append(p)
        if j % coarse and j != n_grid:
            continue
        behind, outside = surface_relation(p, geometry)
        hit = behind | outside
        if hit.any():
            hist = np.stack([b[hit] for b in buffer])  # (B, h, 3) positions at steps j-B+1 .. j
            b_behind, b_outside = surface_relation(hist, geometry)
            first = np.argmax(b_behind | b_outside, axis=0)
            result[active[hit]] = np.minimum((j - len(buffer) + 1 + first) * LANDING_STEP_S, max_age_s)
            keep = ~hit
            active, p, v, k = active[keep], p[keep], v[keep], k[keep]
        buffer = []
        if active.size == 0:
            break
    return result
