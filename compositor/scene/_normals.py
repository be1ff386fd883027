"""Normals and pixel areas of a depth map in one compiled pass (numba; the numpy reference is
:func:`compositor.scene.geometry.normals_and_areas` with ``backend="numpy"``).

The reference makes a dozen float64 temporaries the size of the image (its neighbour
differences, jumps, selections, the cross product, its norm): ~0.38 s of a 1080p frame's
scene geometry on the development machine, on the critical path of the first frame (the
splash simulator starts from it) and of every frame of a depth sequence. This kernel visits
each pixel once with the same operations in the same order, in float64, so it gives the
reference's floats (the tests compare the two bit for bit on real and random depth maps).
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit

_NAN = math.nan
_INF = math.inf
#: The reference's floor on the smaller depth of a pair, ``np.maximum(np.minimum(...), 1e-9)``.
_MIN_DEPTH_M = 1e-9


@njit
def _jump(z_a, z_b):
    """Relative depth jump |z_a - z_b| / max(min(z_a, z_b), 1e-9), inf where not finite (NaN
    propagates through numpy's minimum and maximum: a NaN depth is an infinite jump)."""
    if math.isnan(z_a) or math.isnan(z_b):
        return _INF
    m = z_a if z_a < z_b else z_b
    if m < _MIN_DEPTH_M:
        m = _MIN_DEPTH_M
    dz = abs(z_a - z_b) / m
    return dz if math.isfinite(dz) else _INF


@njit
def normals_areas_kernel(points, depth, edge_jump, normals_out, area_out):
    """Fill ``normals_out`` (H, W, 3) float32 and ``area_out`` (H, W) float32 from ``points``
    (H, W, 3) and ``depth`` (H, W), as ``geometry._normals_and_areas_block`` does."""
    h, w = depth.shape
    d = np.empty((2, 3))  # the pixel's y (row 0) and x (row 1) differences
    fwd = np.empty(3)
    bwd = np.empty(3)
    jumps = np.empty(2)  # the smaller jump of each axis' two sides
    for i in range(h):
        for j in range(w):
            z = np.float64(depth[i, j])
            for axis in range(2):
                n_axis = w if axis == 1 else h
                k = j if axis == 1 else i
                if k + 1 < n_axis:
                    i1, j1 = (i, j + 1) if axis == 1 else (i + 1, j)
                    for c in range(3):
                        fwd[c] = np.float64(points[i1, j1, c]) - np.float64(points[i, j, c])
                    jf = _jump(np.float64(depth[i1, j1]), z)
                else:
                    fwd[:] = _NAN
                    jf = _INF
                if k >= 1:
                    i0, j0 = (i, j - 1) if axis == 1 else (i - 1, j)
                    for c in range(3):
                        bwd[c] = np.float64(points[i, j, c]) - np.float64(points[i0, j0, c])
                    jb = _jump(z, np.float64(depth[i0, j0]))
                else:
                    bwd[:] = _NAN
                    jb = _INF
                if jf <= edge_jump and jb <= edge_jump:  # central
                    for c in range(3):
                        d[axis, c] = 0.5 * (fwd[c] + bwd[c])
                elif jf <= jb:
                    d[axis] = fwd
                else:
                    d[axis] = bwd
                jumps[axis] = jf if jf < jb else jb
            dx0, dx1, dx2 = d[1, 0], d[1, 1], d[1, 2]
            dy0, dy1, dy2 = d[0, 0], d[0, 1], d[0, 2]
            c0 = dx1 * dy2 - dx2 * dy1  # np.cross's order of operations
            c1 = dx2 * dy0 - dx0 * dy2
            c2 = dx0 * dy1 - dx1 * dy0
            norm = math.sqrt((c0 * c0 + c1 * c1) + c2 * c2)
            if jumps[1] > edge_jump or jumps[0] > edge_jump or not math.isfinite(norm) or norm <= 0.0:
                normals_out[i, j, 0] = _NAN
                normals_out[i, j, 1] = _NAN
                normals_out[i, j, 2] = _NAN
                area_out[i, j] = _NAN
                continue
            n0, n1, n2 = c0 / norm, c1 / norm, c2 / norm
            facing = (n0 * np.float64(points[i, j, 0]) + n1 * np.float64(points[i, j, 1])) + n2 * np.float64(
                points[i, j, 2]
            )
            if facing > 0.0:  # orient toward the camera: n . P < 0
                n0, n1, n2 = -n0, -n1, -n2
            normals_out[i, j, 0] = n0
            normals_out[i, j, 1] = n1
            normals_out[i, j, 2] = n2
            area_out[i, j] = norm
