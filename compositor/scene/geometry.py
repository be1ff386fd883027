"""Scene geometry from a depth map: points, normals, inclination, pixel areas (docs/design.md §4).

Normals come from differences of back-projected neighbours: central where
both neighbours lie on the pixel's surface, otherwise one-sided on the side (left/right,
up/down) whose depth changes least; a pixel where
both sides jump by more than :data:`DEPTH_EDGE_RELATIVE_JUMP` of its depth has no normal,
so normals never smear across depth discontinuities (occluding edges, sky).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .camera import Intrinsics

#: Relative depth jump between neighbours above which they are on different surfaces.
#: On a plane, neighbouring depths differ by about 1/(pixels to the plane's vanishing line),
#: so 25 % keeps every plane except its last 4 pixels before the horizon, while the
#: silhouettes that matter (a car against a wall, a chair against the ground) jump more.
DEPTH_EDGE_RELATIVE_JUMP: float = 0.25


def backproject(depth_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Camera-frame points P = z K^-1 [x, y, 1]^T of every pixel centre.

    Parameters
    ----------
    depth_m : (H, W) ndarray
        Planar depth [m]; NaN where there is no surface.
    intrinsics : Intrinsics

    Returns
    -------
    (H, W, 3) float32 ndarray
        Points [m]; NaN where ``depth_m`` is NaN.
    """
    z = np.asarray(depth_m, np.float64)
    h, w = z.shape
    out = np.empty((h, w, 3), np.float32)
    # Intrinsics.rays()'s components (x, y, 1) times the float64 depth, each product rounded
    # to float32 as it is written: the same floats as the (H, W, 3) float64 ray grid times the
    # depth, without its two 50 MB temporaries at 1080p (16 -> 4 ms alone, docs/performance.md)
    cols, rows = intrinsics.ray_axes()
    for r0 in range(0, h, _BACKPROJECT_BAND_ROWS):
        r1 = min(r0 + _BACKPROJECT_BAND_ROWS, h)
        zb = z[r0:r1]
        band = out[r0:r1]
        np.multiply(cols[None, :], zb, out=band[..., 0], casting="same_kind")
        np.multiply(rows[r0:r1, None], zb, out=band[..., 1], casting="same_kind")
        band[..., 2] = zb
    return out


#: Rows of :func:`backproject` computed at a time (a band's float64 products stay in cache).
_BACKPROJECT_BAND_ROWS = 16


def _one_sided(
    points: np.ndarray, depth: np.ndarray, axis: int, edge_jump: float = DEPTH_EDGE_RELATIVE_JUMP
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour difference along ``axis``: central where both neighbours are on the same
    surface, else one-sided on the side with the smaller depth jump."""
    p = points.astype(np.float64)
    z = depth.astype(np.float64)
    n = z.shape[axis]
    fwd = np.full_like(p, np.nan)
    bwd = np.full_like(p, np.nan)
    jf = np.full(z.shape, np.inf)
    jb = np.full(z.shape, np.inf)
    sl = [slice(None)] * 2
    head, tail = list(sl), list(sl)
    head[axis], tail[axis] = slice(0, n - 1), slice(1, n)
    head, tail = tuple(head), tuple(tail)
    diff = p[tail] - p[head]
    dz = np.abs(z[tail] - z[head]) / np.maximum(np.minimum(z[tail], z[head]), 1e-9)
    fwd[head] = diff
    jf[head] = np.where(np.isfinite(dz), dz, np.inf)
    bwd[tail] = diff
    jb[tail] = np.where(np.isfinite(dz), dz, np.inf)
    use_fwd = jf <= jb
    d = np.where(use_fwd[..., None], fwd, bwd)
    both = (jf <= edge_jump) & (jb <= edge_jump)
    d = np.where(both[..., None], 0.5 * (fwd + bwd), d)
    jump = np.minimum(jf, jb)
    return d, jump


def normals_and_areas(
    points_cam_m: np.ndarray,
    depth_m: np.ndarray,
    *,
    edge_jump: float = DEPTH_EDGE_RELATIVE_JUMP,
    backend: str = "kernel",
) -> tuple[np.ndarray, np.ndarray]:
    """Unit surface normals facing the camera and the surface area each pixel sees.

    Parameters
    ----------
    points_cam_m : (H, W, 3) ndarray
    depth_m : (H, W) ndarray
        Planar depth, NaN = no surface.
    edge_jump : float
        Relative depth jump treated as a discontinuity.
    backend : {"kernel", "numpy"}
        ``"kernel"``: one compiled pass (:mod:`._normals`, ~4x faster at 1080p); ``"numpy"``:
        the reference below, which the kernel matches bit for bit (tests/scene).

    Returns
    -------
    normals : (H, W, 3) float32
        NaN where unreliable (holes, both sides across an edge, image borders of 1-px images).
    pixel_area_m2 : (H, W) float32
        |dP/dx x dP/dy| (one pixel step each), NaN where the normal is NaN.
    """
    if backend == "kernel":
        from ._normals import normals_areas_kernel  # numba: compiled or read from its cache

        # float32 or float64 as given (the kernel widens each value to float64, as the
        # reference does); anything else is float64
        points, depth = (
            np.ascontiguousarray(a, a.dtype if a.dtype in (np.float32, np.float64) else np.float64)
            for a in (np.asarray(points_cam_m), np.asarray(depth_m))
        )
        normals = np.empty(points.shape, np.float32)
        area = np.empty(depth.shape, np.float32)
        normals_areas_kernel(points, depth, float(edge_jump), normals, area)
        return normals, area
    if backend != "numpy":
        raise ValueError(f"backend must be 'kernel' or 'numpy', got {backend!r}")
    h = depth_m.shape[0]
    if h <= NORMAL_BAND_ROWS:
        return _normals_and_areas_block(points_cam_m, depth_m, edge_jump)
    # In bands of rows with a one-row halo: every pixel's differences use only its own row and
    # the rows next to it, so the bands give exactly the whole image's result, with a fraction of
    # the float64 temporaries (at 1080p the whole image at once peaked ~0.5 GB above the result).
    normals = np.empty(points_cam_m.shape, np.float32)
    area = np.empty(depth_m.shape, np.float32)
    for r0 in range(0, h, NORMAL_BAND_ROWS):
        r1 = min(r0 + NORMAL_BAND_ROWS, h)
        a, b = max(r0 - 1, 0), min(r1 + 1, h)
        n_band, area_band = _normals_and_areas_block(points_cam_m[a:b], depth_m[a:b], edge_jump)
        normals[r0:r1] = n_band[r0 - a : r0 - a + (r1 - r0)]
        area[r0:r1] = area_band[r0 - a : r0 - a + (r1 - r0)]
    return normals, area


#: Rows per band of :func:`normals_and_areas` (bounds its temporaries; the result is the same).
NORMAL_BAND_ROWS = 64


def _normals_and_areas_block(points_cam_m, depth_m, edge_jump):
    dx, jx = _one_sided(points_cam_m, depth_m, axis=1, edge_jump=edge_jump)
    dy, jy = _one_sided(points_cam_m, depth_m, axis=0, edge_jump=edge_jump)
    cross = np.cross(dx, dy)
    norm = np.linalg.norm(cross, axis=-1)
    bad = (jx > edge_jump) | (jy > edge_jump) | ~np.isfinite(norm) | (norm <= 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = cross / norm[..., None]
    # orient toward the camera: n . P < 0
    facing = np.einsum("hwc,hwc->hw", n, points_cam_m.astype(np.float64))
    n = np.where((facing > 0)[..., None], -n, n)
    n[bad] = np.nan
    area = np.where(bad, np.nan, norm)
    return n.astype(np.float32), area.astype(np.float32)


def surface_table_rows(normals: np.ndarray, points_of, depth: np.ndarray, band_rows: int) -> np.ndarray:
    """Per-pixel rows (n_x, n_y, n_z, n . P, depth), (N, 5) float32: what the splash landing
    search reads of a pixel (``impacts._ballistics``), one 20-byte row per lookup.

    Computed in bands of ``band_rows`` rows (the float64 temporaries of a band are ~4 MB, where
    the whole 1080p frame's were ~150 MB); the same arithmetic per row, so the same floats.

    Parameters
    ----------
    normals : (N, 3) float32 ndarray
    points_of : callable
        ``points_of(a, b) -> (b - a, 3)``: the points of rows ``a:b`` [m].
    depth : (N,) float32 ndarray
    band_rows : int

    Returns
    -------
    (N, 5) float32 ndarray
        n . P to ~1e-7 relative (a micrometre at 10 m), as float32 as the geometry is.
    """
    n_rows = normals.shape[0]
    table = np.empty((n_rows, 5), np.float32)
    for a in range(0, n_rows, band_rows):
        b = min(a + band_rows, n_rows)
        n = normals[a:b]
        p = np.asarray(points_of(a, b))
        table[a:b, :3] = n
        # n . P in float64, summed x + y + z in that order (what np.sum over the three
        # products did, without the (band, 3) float64 temporaries)
        dot = n[:, 0].astype(np.float64) * p[:, 0]
        dot += n[:, 1].astype(np.float64) * p[:, 1]
        dot += n[:, 2].astype(np.float64) * p[:, 2]
        table[a:b, 3] = dot
        table[a:b, 4] = depth[a:b]
    return table


#: Rows of :func:`surface_table_rows` computed at a time (64k rows: 1.5 MB per float64 (N, 3)
#: temporary).
SURFACE_TABLE_BAND_ROWS = 65536


def inclination_deg(normals_cam: np.ndarray, fall_direction_cam: np.ndarray) -> np.ndarray:
    """Inclination alpha = angle between the normal n and -d (0° = head-on), docs/design.md §4.

    Parameters
    ----------
    normals_cam : (..., 3) ndarray
        Unit normals.
    fall_direction_cam : (3,) or (..., 3) ndarray
        Unit fall direction d (velocity of the drop relative to the surface).

    Returns
    -------
    (...) ndarray
        Degrees in [0, 180]; > 90 means the surface faces away from the rain.
    """
    d = np.asarray(fall_direction_cam, np.float64)
    cosang = np.clip(-np.sum(np.asarray(normals_cam, np.float64) * d, axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cosang))


@dataclass(frozen=True)
class SceneGeometry:
    """Everything the splash stage needs to know about the visible surfaces.

    Attributes
    ----------
    intrinsics : Intrinsics
    up_cam : (3,) ndarray
        Unit world up in camera coordinates.
    depth_m : (H, W) float32
        Planar depth, NaN = no surface.
    points_cam_m : (H, W, 3) float32
        :func:`backproject` of ``depth_m``, computed on each access (a property, not kept:
        24 MB at 1080p held for the whole render, issue 17's peak memory); the points of a few
        pixels are :meth:`points_at`.
    normals_cam : (H, W, 3) float32
        Unit, facing the camera; NaN where unreliable. From :func:`build_scene_geometry`, a view
        of the first three columns of ``surface_table`` (not C-contiguous).
    pixel_area_m2 : (H, W) float32
        Surface area seen by each pixel; NaN where the normal is NaN.
    labels : (H, W) int32
        Material label per pixel (-1 = none).
    materials : dict[int, SplashMaterial or None]
        Label -> splash material (None = no splashes on it).
    surface_velocity_m_s : dict[int, (3,) ndarray]
        Per-label surface velocity in the camera frame; a missing label is still.
    surface_table : (H*W, 5) float32, optional
        :func:`surface_table_rows` of the geometry, what the splash landing search reads; made
        by :func:`build_scene_geometry`, which keeps the normals in it (one copy of them, not
        two: 24 MB at 1080p, issue 17's peak memory). None: built on first use.
    """

    intrinsics: Intrinsics
    up_cam: np.ndarray
    depth_m: np.ndarray
    normals_cam: np.ndarray
    pixel_area_m2: np.ndarray
    labels: np.ndarray
    materials: Mapping[int, Any] = field(default_factory=dict)
    surface_velocity_m_s: Mapping[int, np.ndarray] = field(default_factory=dict)
    surface_table: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth_m.shape

    @property
    def points_cam_m(self) -> np.ndarray:
        """(H, W, 3) float32 camera-frame points of every pixel centre [m] (:func:`backproject`
        of ``depth_m``; computed on each access)."""
        return backproject(self.depth_m, self.intrinsics)

    def points_at(self, flat: np.ndarray) -> np.ndarray:
        """(E, 3) float32 camera-frame points [m] of the pixels at flat indices ``flat`` (E,),
        ``row * W + col``: the rows of ``points_cam_m.reshape(-1, 3)``, the same floats
        (:func:`backproject`'s products of the float64 ray and depth, rounded to float32)."""
        flat = np.asarray(flat, np.int64)
        intr = self.intrinsics
        rows, cols = np.divmod(flat, self.depth_m.shape[1])
        z = self.depth_m.reshape(-1)[flat].astype(np.float64)
        out = np.empty((flat.shape[0], 3), np.float32)
        out[:, 0] = ((cols + 0.5 - intr.cx) / intr.fx) * z
        out[:, 1] = ((rows + 0.5 - intr.cy) / intr.fy) * z
        out[:, 2] = z
        return out


def build_scene_geometry(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    up_cam: np.ndarray,
    labels: np.ndarray | None = None,
    materials: Mapping[int, Any] | None = None,
    surface_velocity_m_s: Mapping[int, np.ndarray] | None = None,
) -> SceneGeometry:
    """Back-project a depth map and attach materials.

    Parameters
    ----------
    depth_m : (H, W) ndarray
        Planar depth [m], NaN = no surface.
    intrinsics : Intrinsics
    up_cam : (3,) ndarray
        World up, camera frame.
    labels : (H, W) int ndarray, optional
        Material labels; default: every surface pixel is label 0.
    materials : mapping, optional
        Label -> SplashMaterial or None.
    surface_velocity_m_s : mapping, optional
        Label -> (3,) surface velocity [m/s], camera frame.
    """
    depth = np.asarray(depth_m, np.float32)
    h, w = depth.shape
    if (w, h) != (intrinsics.width, intrinsics.height):
        raise ValueError(f"depth is {w}x{h} but the camera is {intrinsics.width}x{intrinsics.height}")
    points = backproject(depth, intrinsics)
    normals, area = normals_and_areas(points, depth)
    # the normals are kept once, in the landing search's table (its first three columns)
    flat_points = points.reshape(-1, 3)
    table = surface_table_rows(
        normals.reshape(-1, 3), lambda a, b: flat_points[a:b], depth.reshape(-1), SURFACE_TABLE_BAND_ROWS
    )
    if labels is None:
        labels = np.where(np.isfinite(depth), 0, -1).astype(np.int32)
    labels = np.asarray(labels, np.int32)
    up = np.asarray(up_cam, np.float64)
    return SceneGeometry(
        intrinsics=intrinsics,
        up_cam=up / np.linalg.norm(up),
        depth_m=depth,
        normals_cam=table[:, :3].reshape(h, w, 3),
        pixel_area_m2=area,
        labels=labels,
        materials=dict(materials or {}),
        surface_velocity_m_s={k: np.asarray(v, np.float64) for k, v in (surface_velocity_m_s or {}).items()},
        surface_table=table,
    )
