"""A deterministic, wrapping field of falling rain drops (docs/design.md §7).

Geometry
--------
The view volume is the camera frustum between ``near_m`` and ``far_m`` (planar depth).
It is cut into slabs by planes ``q = const`` with ``q = p · n_s``. ``n_s`` is chosen
perpendicular to every drop velocity (all velocities ``-u v_T(D) + w`` lie in the plane
spanned by the world up ``u`` and the wind ``w``), and as close to the camera's optical axis as
that allows, so drops move *inside* their slab and never cross into another one: with no wind
``n_s`` is the horizontal projection of the optical axis and a slab is a range of horizontal
distance. (When the wind blows almost along the optical axis no such ``n_s`` slices depth; we
then fall back to the horizontal forward axis and drops also wrap across their slab's depth
range, a visible jump for the few that do; documented limitation.)

Each slab owns a box, aligned with ``(a1, a2, n_s)`` (``a1`` along the fall), that bounds the
slab's part of the frustum plus a lateral margin of ``margin_s`` seconds of the fastest drop.
The box is a 3-torus: drop ``j`` of slab ``k`` starts at a uniform random point ``p0`` and is at
``wrap(p0 + v t)`` at time ``t``, so its position is a pure function of ``(seed, k, j, t)``:
any frame can be rendered alone, a drop moves continuously while it is in view (it wraps
only outside the view, inside the margin), and the uniform distribution is stationary in
time. A streak runs from the (wrapped) position at shutter open to that plus ``v T``.

Moving cameras
--------------
For a matchmoved plate the field lives in a fixed *shot frame* (the camera frame of one
reference pose, the first of the track) instead of the camera's: ``up_cam`` and ``wind_m_s``
are given in that frame and every drop's shot-frame position is the same pure function of
``(seed, k, j, t)``, so the rain is locked to the world while the camera moves. The slabs
and boxes then bound the convex hull of the frusta of every pose the shot will be drawn
from (``shot_from_camera_m``), not one frustum; their keep fractions and weights are those
of a uniform thinning of each slab, so the expected energy seen by *any* of those cameras is
still that of the full field (slabs ordered by the reference camera's depth put less
detail where a camera far from the reference looks: noise, not bias). A streak's ends are
the drop at shutter open seen from the camera at shutter open and the drop at shutter close
seen from the camera at shutter close: the camera's own motion during the exposure smears
it (a straight segment between those two points; over one exposure a pan turns by a degree
or two, where the curvature of the true path is below a pixel).

Level of detail (energy-preserving thinning)
--------------------------------------------
The Marshall–Palmer density gives millions of drops out to 30 m. Slab ``k`` expects
``e_k = n V_k`` drops in view (``V_k`` the exact volume of its frustum part). The budget
``max_drops`` is spread by water-filling: a cap ``c`` with ``Σ min(e_k, c) = max_drops``; slab k
keeps the fraction ``p_k = min(1, c / e_k)`` of its drops and each kept drop carries the weight
``n V_box,k / N_k ≈ 1 / p_k`` (``N_k`` the number generated in the box), so the expected
``Σ weight × π r_px²`` — the rain coverage of every pixel, ``n π E[r²] Δz`` along its ray —
is exactly that of the full field (:func:`compositor.rain.drops.rain_optical_depth`). Near
slabs (few, large drops) are never thinned; far slabs trade many faint sub-pixel drops for
fewer, proportionally stronger ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..errors import SettingsError
from ..gl.batches import StreakBatch
from ..scene.camera import Intrinsics, normalise_up
from .drops import (
    D_MAX_MM,
    D_MIN_MM,
    number_density_per_m3,
    sample_diameters_mm,
    terminal_speed_m_s,
)

#: How many times ``max_drops`` the field of a moving camera may hold: the hull of a shot's
#: frusta is a few frusta for a pan or a short dolly (each view then keeps about
#: ``max_drops``); for a long travelling shot the bound keeps memory and time per frame at
#: most this many times a static camera's, and the views get sparser (heavier) far drops.
MAX_HULL_BUDGET_GROWTH = 8.0

#: Edges of the view frustum as pairs of corner indices (0-3 near face, 4-7 far face).
_FRUSTUM_EDGES = (
    (0, 1), (1, 2), (2, 3), (3, 0),
    (4, 5), (5, 6), (6, 7), (7, 4),
    (0, 4), (1, 5), (2, 6), (3, 7),
)  # fmt: skip


@dataclass(frozen=True)
class _Slab:
    """One depth slab: its torus box and its drops (frame F = rows of ``DropField.frame``)."""

    q_range_m: tuple[float, float]
    box_lo_m: np.ndarray  # (3,) in frame F
    box_size_m: np.ndarray  # (3,)
    wrap_axes: np.ndarray  # (3,) bool
    expected_in_view: float
    keep_fraction: float
    weight: float
    start_f_m: np.ndarray  # (N, 3) positions at t = 0 in frame F
    diameter_mm: np.ndarray  # (N,)
    velocity_cam_m_s: np.ndarray  # (N, 3)
    phase0: np.ndarray  # (N,) oscillation phase offset in [0, 1)
    index0: int  # global index of the slab's first drop


class DropField:
    """Rain drops around a static camera, deterministic in ``(seed, drop index, time)``.

    Parameters
    ----------
    intrinsics : Intrinsics
        The camera.
    up_cam : (3,) array_like
        World up in camera coordinates.
    rain_rate_mm_h : float
        Rain rate R [mm/h] (Marshall–Palmer).
    seed : int
        Seed of the field; the same seed gives the same drops.
    wind_m_s : (3,) array_like
        Wind velocity in the camera frame [m/s]; drops drift with it (velocity
        ``-u v_T(D) + wind``).
    near_m, far_m : float
        Planar depth range of the simulated rain. Beyond ``far_m`` rain is not drawn as drops.
    max_drops : int
        Expected number of drops in view after thinning (the level-of-detail budget). For a
        moving camera, per view: the field's budget grows with the hull of the frusta, up to
        :data:`MAX_HULL_BUDGET_GROWTH` times.
    d_min_mm, d_max_mm : float
        Diameter truncation (see :mod:`compositor.rain.drops`).
    n_slabs : int
        Number of level-of-detail slabs (geometrically spaced).
    margin_s : float
        Lateral margin of each box, in seconds of travel of the fastest drop; drops wrap only
        inside this margin, out of view, as long as frames are less than ``margin_s`` apart.
    shot_from_camera_m : (F, 4, 4) array_like, optional
        A moving camera: the rigid transforms [m] from the camera at every time the field
        will be drawn from (shutter open and close of every frame) to the field's shot
        frame, in which ``up_cam`` and ``wind_m_s`` are then given. None: a static camera
        whose frame is the shot frame.

    Attributes
    ----------
    expected_drops_in_view : float
        ``n × V``: the Marshall–Palmer number density times the frustum volume between
        ``near_m`` and ``far_m`` (what the un-thinned field has in view on average).
    number_density_per_m3 : float
    frame : (3, 3) float64
        Rows ``a1, a2, n_s`` of the slab frame, in camera coordinates.
    """

    def __init__(
        self,
        intrinsics: Intrinsics,
        up_cam,
        rain_rate_mm_h: float,
        *,
        seed: int = 0,
        wind_m_s=(0.0, 0.0, 0.0),
        near_m: float = 0.5,
        far_m: float = 30.0,
        max_drops: int = 200_000,
        d_min_mm: float = D_MIN_MM,
        d_max_mm: float = D_MAX_MM,
        n_slabs: int = 24,
        margin_s: float = 0.05,
        shot_from_camera_m=None,
    ):
        if not (0.0 < near_m < far_m) or not math.isfinite(far_m):
            raise SettingsError(f"rain depth range must satisfy 0 < near < far, got {near_m}, {far_m}")
        if int(max_drops) < 1:
            raise SettingsError(f"max_drops must be >= 1, got {max_drops}")
        if int(n_slabs) < 1:
            raise SettingsError(f"n_slabs must be >= 1, got {n_slabs}")
        wind = np.asarray(wind_m_s, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(wind)):
            raise SettingsError(f"--wind must be finite X,Y,Z m/s, got {tuple(wind)}")
        self.intrinsics = intrinsics
        self.up_cam = normalise_up(up_cam)
        self.wind_m_s = wind
        self.rain_rate_mm_h = float(rain_rate_mm_h)
        self.seed = int(seed)
        self.near_m, self.far_m = float(near_m), float(far_m)
        self.d_min_mm, self.d_max_mm = float(d_min_mm), float(d_max_mm)
        self.number_density_per_m3 = number_density_per_m3(rain_rate_mm_h, d_min_mm, d_max_mm)

        k = intrinsics
        frustum_volume_m3 = (k.width / k.fx) * (k.height / k.fy) * (self.far_m**3 - self.near_m**3) / 3.0
        self.expected_drops_in_view = self.number_density_per_m3 * frustum_volume_m3

        self.frame, moves_across_slabs = self._slab_frame()
        corners = self._frustum_corners()
        self._hull_vertices = None
        if shot_from_camera_m is not None:
            poses = np.asarray(shot_from_camera_m, dtype=np.float64).reshape(-1, 4, 4)
            if not np.all(np.isfinite(poses)):
                raise SettingsError("camera poses must be finite")
            every = np.concatenate([corners @ m[:3, :3].T + m[:3, 3] for m in poses])
            one_view_m3 = frustum_volume_m3
            try:
                hull = ConvexHull(every)
                corners = every[hull.vertices]
                frustum_volume_m3 = float(hull.volume)  # the union's hull: what the field covers
            except QhullError:  # every pose the same (or collinear corners): one frustum
                corners = every[:8]
            self._hull_vertices = corners
            # max_drops is a budget per view: spread over the hull it would leave each camera a
            # fraction of it (sparse, heavy drops), so it grows with the hull, up to a bound
            growth = min(frustum_volume_m3 / one_view_m3, MAX_HULL_BUDGET_GROWTH)
            max_drops = int(round(int(max_drops) * max(growth, 1.0)))
        q = corners @ self.frame[2]
        q_lo, q_hi = float(q.min()), float(q.max())
        s0 = max(q_lo, self.near_m)
        edges = q_lo - s0 + s0 * ((q_hi - q_lo + s0) / s0) ** (np.arange(n_slabs + 1) / n_slabs)
        edges[0], edges[-1] = q_lo, q_hi

        v_max = float(terminal_speed_m_s(self.d_max_mm)) + float(np.linalg.norm(wind))
        margin_m = v_max * float(margin_s)

        pieces = []
        for i in range(n_slabs):
            pts = self._slab_polytope(corners, edges[i], edges[i + 1])
            try:
                vol = float(ConvexHull(pts).volume) if len(pts) >= 4 else 0.0
            except QhullError:
                vol = 0.0
            pieces.append((pts, vol))
        # scale the exact hull volumes so they add up to the analytic frustum volume (they do
        # to rounding; this removes the rounding)
        total = sum(v for _, v in pieces)
        expected = np.array([v for _, v in pieces]) * (frustum_volume_m3 / total if total else 0)
        expected *= self.number_density_per_m3
        cap = _water_fill_cap(expected, float(max_drops))

        self._slabs: list[_Slab] = []
        index0 = 0
        for i, (pts, _) in enumerate(pieces):
            if expected[i] <= 0.0:
                continue
            f = pts @ self.frame.T
            lo, hi = f.min(axis=0), f.max(axis=0)
            lo[:2] -= margin_m
            hi[:2] += margin_m
            lo[2], hi[2] = edges[i], edges[i + 1]
            size = hi - lo
            box_volume = float(np.prod(size))
            keep = min(1.0, cap / expected[i])
            n_full = self.number_density_per_m3 * box_volume
            n_gen = int(round(keep * n_full))
            if n_gen < 1:
                continue
            rng = np.random.default_rng([self.seed, i, 0x52414E])
            start = lo + rng.random((n_gen, 3)) * size
            diam = sample_diameters_mm(rng, n_gen, rain_rate_mm_h, d_min_mm=d_min_mm, d_max_mm=d_max_mm)
            vel = -terminal_speed_m_s(diam)[:, None] * self.up_cam + wind
            phase0 = rng.random(n_gen)
            wrap = np.array([True, True, moves_across_slabs])
            self._slabs.append(
                _Slab(
                    (float(edges[i]), float(edges[i + 1])),
                    lo, size, wrap, float(expected[i]), keep, n_full / n_gen,
                    start, diam, vel, phase0, index0,
                )
            )  # fmt: skip
            index0 += n_gen
        self.n_drops_total = index0

    # -- geometry -------------------------------------------------------------------------
    def _slab_frame(self) -> tuple[np.ndarray, bool]:
        """Rows (a1, a2, n_s); whether drops move across slabs (the fallback case)."""
        u = self.up_cam
        z = np.array([0.0, 0.0, 1.0])
        w_perp = self.wind_m_s - (self.wind_m_s @ u) * u
        n_s = None
        if np.linalg.norm(w_perp) > 1e-6:
            c = np.cross(u, w_perp)
            c /= np.linalg.norm(c)
            if abs(c @ z) >= 0.3:  # slices depth well enough
                n_s = c if c @ z > 0 else -c
        moves = False
        if n_s is None:
            h = z - (z @ u) * u
            if np.linalg.norm(h) < 1e-6:  # looking straight up or down: slice along the fall
                h, moves = u.copy(), True
            n_s = h / np.linalg.norm(h)
            if n_s @ z < 0:  # q grows away from the camera, so slabs are thin near it
                n_s = -n_s
            moves = moves or np.linalg.norm(w_perp) > 1e-6 or abs(self.wind_m_s @ n_s) > 1e-9
        a1 = -u - (-u @ n_s) * n_s
        if np.linalg.norm(a1) < 1e-6:
            a1 = np.array([1.0, 0.0, 0.0]) - n_s[0] * n_s
        a1 /= np.linalg.norm(a1)
        a2 = np.cross(n_s, a1)
        return np.stack([a1, a2, n_s]), bool(moves)

    def _frustum_corners(self) -> np.ndarray:
        k = self.intrinsics
        px = np.array([[0.0, 0.0], [k.width, 0.0], [k.width, k.height], [0.0, k.height]])
        rays = np.stack([(px[:, 0] - k.cx) / k.fx, (px[:, 1] - k.cy) / k.fy, np.ones(4)], axis=1)
        return np.concatenate([rays * self.near_m, rays * self.far_m])

    def _slab_polytope(self, corners: np.ndarray, qa: float, qb: float) -> np.ndarray:
        """Vertices of frustum ∩ {qa <= q <= qb}: corners inside plus edge/plane crossings.

        For a moving camera ``corners`` are the vertices of the frusta's convex hull; the
        crossings of every vertex pair then include those of every hull edge (the other
        pairs' crossings lie inside the hull and do not change the slab's hull).
        """
        n_s = self.frame[2]
        q = corners @ n_s
        eps = 1e-12 * max(1.0, abs(qb))
        pts = [c for c, qc in zip(corners, q, strict=True) if qa - eps <= qc <= qb + eps]
        if self._hull_vertices is None:
            pairs = _FRUSTUM_EDGES
        else:
            pairs = [(i, j) for i in range(len(corners)) for j in range(i + 1, len(corners))]
        for i, j in pairs:
            for plane in (qa, qb):
                dq = q[j] - q[i]
                if abs(dq) < 1e-15:
                    continue
                s = (plane - q[i]) / dq
                if 0.0 <= s <= 1.0:
                    pts.append(corners[i] + s * (corners[j] - corners[i]))
        return np.array(pts).reshape(-1, 3)

    def _batch_compiled(self, time_open_s: float, exposure_s: float, appearance) -> StreakBatch:
        """:meth:`batch` of a static camera through :func:`._kernels.slab_streaks`."""
        from . import _kernels

        axes = _appearance_axes(appearance)
        if axes is None or not (_increasing(axes[6]) and _increasing(axes[7])):
            # an appearance of its own kind (its own layer_for), or grids nearest_index
            # searches by its table
            return self.batch(time_open_s, exposure_s, appearance, backend="numpy")
        if not self._slabs:
            return StreakBatch.empty()
        k = self.intrinsics
        n = sum(len(s.diameter_mm) for s in self._slabs)
        start = np.empty((n, 3), np.float32)
        end = np.empty((n, 3), np.float32)
        radius = np.empty(n, np.float32)
        layer = np.empty(n, np.int32)
        weight = np.empty(n, np.float32)
        m = 0
        for s in self._slabs:
            m = _kernels.slab_streaks(
                s.start_f_m, s.velocity_cam_m_s, self.frame, s.box_lo_m, s.box_size_m, s.wrap_axes,
                time_open_s, exposure_s, float(self.near_m), float(self.far_m),
                float(k.fx), float(k.fy), float(k.cx), float(k.cy), int(k.width), int(k.height),
                s.diameter_mm, s.phase0, float(s.weight), *axes,
                start, end, radius, layer, weight, m,
            )  # fmt: skip
        return StreakBatch(start[:m], end[:m], radius[:m], layer[:m], weight[:m])

    # -- queries --------------------------------------------------------------------------
    @property
    def slab_keep_fractions(self) -> np.ndarray:
        """Kept fraction ``p_k`` of each populated slab, near to far."""
        return np.array([s.keep_fraction for s in self._slabs])

    def positions_cam_m(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Every drop's centre at ``time_s`` (camera frame, (N, 3)) and its global index (N,)."""
        out, idx = [], []
        for s in self._slabs:
            out.append(self._slab_positions(s, time_s))
            idx.append(s.index0 + np.arange(len(s.diameter_mm)))
        if not out:
            return np.zeros((0, 3)), np.zeros(0, np.int64)
        return np.concatenate(out), np.concatenate(idx)

    def _slab_positions(self, s: _Slab, time_s: float) -> np.ndarray:
        vel_f = s.velocity_cam_m_s @ self.frame.T
        f = s.start_f_m + vel_f * float(time_s) - s.box_lo_m
        f = np.where(s.wrap_axes, np.mod(f, s.box_size_m), f) + s.box_lo_m
        return f @ self.frame

    def batch(
        self,
        time_open_s: float,
        exposure_s: float,
        appearance=None,
        *,
        camera_from_shot_open_m=None,
        camera_from_shot_close_m=None,
        backend: str = "kernel",
    ) -> StreakBatch:
        """The streaks of one exposure.

        Parameters
        ----------
        time_open_s : float
            Shutter-open time [s] (frame k of a video at fps: ``(k - 1) / fps`` or similar).
        exposure_s : float
            Exposure T [s].
        appearance : StreakAppearance or None
            Chooses each drop's texture layer (view elevation x oscillation phase); 0 if None.
        camera_from_shot_open_m, camera_from_shot_close_m : (4, 4) array_like, optional
            A moving camera: the rigid transforms from the shot frame to the camera at
            shutter open and at shutter close (both or neither). The streak starts at the
            drop's shutter-open position in the shutter-open camera and ends at its
            shutter-close position in the shutter-close camera.
        backend : {"kernel", "numpy"}
            A static camera's streaks through the compiled pass
            (:func:`compositor.rain._kernels.slab_streaks`, one loop per drop) or the numpy
            arrays below, its reference (the tests compare them); a moving camera's always
            take numpy.

        Returns
        -------
        StreakBatch
            Drops whose shutter-open centre lies in ``[near_m, far_m]`` depth and whose streak's
            projected bounding box overlaps the image. Each physical drop appears in at most
            one slab, so counts and weights add up.
        """
        if not (exposure_s >= 0.0) or not math.isfinite(exposure_s):
            raise SettingsError(f"exposure must be a non-negative number of seconds, got {exposure_s}")
        k = self.intrinsics
        moving = camera_from_shot_open_m is not None or camera_from_shot_close_m is not None
        if moving:
            if camera_from_shot_open_m is None or camera_from_shot_close_m is None:
                raise ValueError("give the camera at shutter open and at shutter close, or neither")
            m_open = np.asarray(camera_from_shot_open_m, dtype=np.float64)
            m_close = np.asarray(camera_from_shot_close_m, dtype=np.float64)
        if backend not in ("kernel", "numpy"):
            raise ValueError(f"backend must be 'kernel' or 'numpy', got {backend!r}")
        if backend == "kernel" and not moving:
            return self._batch_compiled(float(time_open_s), float(exposure_s), appearance)
        starts, ends, radii, weights, layers = [], [], [], [], []
        for s in self._slabs:
            p0 = self._slab_positions(s, time_open_s)
            p1 = p0 + s.velocity_cam_m_s * float(exposure_s)
            if moving:
                p0 = p0 @ m_open[:3, :3].T + m_open[:3, 3]
                p1 = p1 @ m_close[:3, :3].T + m_close[:3, 3]
            ok = (p0[:, 2] >= self.near_m) & (p0[:, 2] <= self.far_m) & (p1[:, 2] > 0.0)
            z0 = np.where(ok, p0[:, 2], 1.0)
            z1 = np.where(ok, p1[:, 2], 1.0)
            x0 = k.fx * p0[:, 0] / z0 + k.cx
            y0 = k.fy * p0[:, 1] / z0 + k.cy
            x1 = k.fx * p1[:, 0] / z1 + k.cx
            y1 = k.fy * p1[:, 1] / z1 + k.cy
            r_px = 0.5e-3 * s.diameter_mm * k.fx / np.minimum(z0, z1)
            ok &= (np.maximum(x0, x1) + r_px >= 0) & (np.minimum(x0, x1) - r_px <= k.width)
            ok &= (np.maximum(y0, y1) + r_px >= 0) & (np.minimum(y0, y1) - r_px <= k.height)
            sel = np.nonzero(ok)[0]
            starts.append(p0[sel])
            ends.append(p1[sel])
            radii.append(0.5e-3 * s.diameter_mm[sel])
            weights.append(np.full(sel.size, s.weight))
            if appearance is None:
                layers.append(np.zeros(sel.size, np.int32))
            else:
                n_ph = appearance.n_phases
                ph = np.mod(s.phase0[sel] + time_open_s / appearance.oscillation_period_s, 1.0)
                phase = np.minimum((ph * n_ph).astype(np.int64), n_ph - 1)
                d = p0[sel] / np.linalg.norm(p0[sel], axis=1, keepdims=True)
                if moving:  # the database is indexed in the shot frame, where the fall is
                    d = d @ m_open[:3, :3]
                layers.append(appearance.layer_for(d, phase))
        if not starts:
            return StreakBatch.empty()
        return StreakBatch(
            np.concatenate(starts).astype(np.float32),
            np.concatenate(ends).astype(np.float32),
            np.concatenate(radii).astype(np.float32),
            np.concatenate(layers).astype(np.int32),
            np.concatenate(weights).astype(np.float32),
        )


def _appearance_axes(appearance) -> tuple:
    """What :func:`._kernels.slab_streaks` reads of a ``StreakAppearance`` (or of None): whether
    to choose layers, the phases, period, fall direction, azimuth axes and the two grids; None
    for any other object with a ``layer_for`` (the kernel only knows the database's rule)."""
    from .appearance import StreakAppearance, azimuth_axes

    if appearance is None:
        z3, one = np.zeros(3), np.zeros(1)
        return False, 1, 1.0, z3, z3, z3, one, one
    if type(appearance).layer_for is not StreakAppearance.layer_for:
        return None

    along, across = azimuth_axes(appearance.fall_dir_cam)
    return (
        True,
        int(appearance.n_phases),
        float(appearance.oscillation_period_s),
        np.ascontiguousarray(appearance.fall_dir_cam, np.float64),
        along,
        across,
        np.ascontiguousarray(appearance.elevations_deg, np.float64),
        np.ascontiguousarray(appearance.azimuths_deg, np.float64),
    )


def _increasing(grid: np.ndarray) -> bool:
    return grid.size < 2 or bool(np.all(np.diff(grid) > 0))


def _water_fill_cap(expected: np.ndarray, budget: float) -> float:
    """The cap c with ``Σ min(e_k, c) = budget`` (inf when the whole field fits)."""
    e = np.sort(np.asarray(expected, float))
    if e.sum() <= budget:
        return math.inf
    remaining, n = budget, e.size
    for i, ei in enumerate(e):
        share = remaining / (n - i)
        if ei >= share:
            return share
        remaining -= ei
    return math.inf
