"""The drop field's streaks of one exposure as one compiled pass per slab (numba; issue 17).

:func:`slab_streaks` is what :meth:`compositor.rain.field.DropField.batch` does with numpy for
a static camera, per drop instead of per array: the drop's wrapped position at shutter open
in the slab's torus (docs/design.md §7), its end at shutter close, the depth and image tests,
and for a kept drop its texture layer (``StreakAppearance.layer_for``: the nearest tabulated
view elevation and azimuth, and the oscillation phase). The numpy code stays the reference
(``DropField.batch(..., backend="numpy")`` and every moving camera); the tests hold the two
together. The arithmetic is the reference's, operation for operation, except that its 3x3
products go through BLAS (which may fuse or reorder the multiply-adds: positions can differ
in the last bit of float64, ~1e-15 m at 10 m, below the float32 of the output).
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit

_RAD_TO_DEG = 180.0 / math.pi


@njit
def _nearest(v, grid):
    """``appearance.nearest_index`` of one value on an increasing grid (0 for a non-finite
    value, as its argmin fallback gives)."""
    if not np.isfinite(v):
        return 0
    n = grid.size
    hi = np.searchsorted(grid, v)  # side="left"
    if hi > n - 1:
        hi = n - 1
    lo = hi - 1 if hi > 0 else 0
    return hi if abs(v - grid[hi]) < abs(v - grid[lo]) else lo


@njit
def _np_mod(a, b):
    """numpy's float ``mod`` (``npy_divmod``): the remainder with the sign of ``b`` (``a``
    itself, exactly, when already in (0, b): the axes a drop does not move along, without
    the call to fmod)."""
    if 0.0 < a < b:
        return a
    m = np.fmod(a, b)
    if m != 0.0:
        if (b < 0.0) != (m < 0.0):
            m += b
    else:
        m = math.copysign(0.0, b)
    return m


@njit
def slab_streaks(start_f, velocity_cam, frame, box_lo, box_size, wrap, time_s, exposure_s, near_m, far_m,
                 fx, fy, cx, cy, width, height, diameter_mm, phase0, weight, with_layers, n_phases,
                 period_s, fall, h_axis, c_axis, elevations, azimuths,
                 start_out, end_out, radius_out, layer_out, weight_out, k):  # fmt: skip
    """Append the streaks of one slab's drops to the outputs from row ``k``; returns the next row.

    Parameters
    ----------
    start_f, velocity_cam : (N, 3) float64
        The slab's drops: start in the slab frame F [m], velocity in the camera frame [m/s].
    frame : (3, 3) float64
        Rows (a1, a2, n_s): the frame F (``DropField.frame``).
    box_lo, box_size : (3,) float64
        The slab's torus box in F [m]; ``wrap`` (3,) bool its wrapping axes.
    time_s, exposure_s, near_m, far_m : float
    fx, fy, cx, cy : float
        Intrinsics [px]; ``width``, ``height`` the image [px].
    diameter_mm, phase0 : (N,) float64
    weight : float
        The slab's level-of-detail weight.
    with_layers : bool
        Whether to choose texture layers (else 0); then ``n_phases``, ``period_s``, the unit
        fall direction ``fall``, the azimuth axes ``h_axis`` and ``c_axis = fall x h_axis``
        (3,), and the increasing grids ``elevations`` (E,) and ``azimuths`` (A,) [deg] of
        the appearance (``StreakAppearance``; A = 1: no azimuth).
    start_out, end_out : (M, 3) float32
    radius_out, weight_out : (M,) float32
    layer_out : (M,) int32
    k : int

    Returns
    -------
    int
        ``k`` plus the slab's streaks written.
    """
    n = start_f.shape[0]
    n_elev = elevations.size
    use_azimuth = azimuths.size > 1
    f = np.empty(3)
    for i in range(n):
        # DropField._slab_positions at time_s, then the end at shutter close
        v0, v1, v2 = velocity_cam[i, 0], velocity_cam[i, 1], velocity_cam[i, 2]
        for c in range(3):
            vf = v0 * frame[c, 0] + v1 * frame[c, 1] + v2 * frame[c, 2]
            fc = start_f[i, c] + vf * time_s - box_lo[c]
            if wrap[c]:
                fc = _np_mod(fc, box_size[c])
            f[c] = fc + box_lo[c]
        p0x = f[0] * frame[0, 0] + f[1] * frame[1, 0] + f[2] * frame[2, 0]
        p0y = f[0] * frame[0, 1] + f[1] * frame[1, 1] + f[2] * frame[2, 1]
        p0z = f[0] * frame[0, 2] + f[1] * frame[1, 2] + f[2] * frame[2, 2]
        p1x = p0x + v0 * exposure_s
        p1y = p0y + v1 * exposure_s
        p1z = p0z + v2 * exposure_s
        if not (p0z >= near_m and p0z <= far_m and p1z > 0.0):
            continue
        x0 = fx * p0x / p0z + cx
        y0 = fy * p0y / p0z + cy
        x1 = fx * p1x / p1z + cx
        y1 = fy * p1y / p1z + cy
        r_px = 0.5e-3 * diameter_mm[i] * fx / min(p0z, p1z)
        if not (max(x0, x1) + r_px >= 0 and min(x0, x1) - r_px <= width):
            continue
        if not (max(y0, y1) + r_px >= 0 and min(y0, y1) - r_px <= height):
            continue
        layer = 0
        if with_layers:
            ph = _np_mod(phase0[i] + time_s / period_s, 1.0)
            phase = min(np.int64(ph * n_phases), n_phases - 1)
            norm = math.sqrt(p0x * p0x + p0y * p0y + p0z * p0z)
            dx, dy, dz = p0x / norm, p0y / norm, p0z / norm
            # StreakAppearance.view_elevation_deg normalises the ray again
            norm2 = math.sqrt(dx * dx + dy * dy + dz * dz)
            ex, ey, ez = dx / norm2, dy / norm2, dz / norm2
            s = min(max(ex * fall[0] + ey * fall[1] + ez * fall[2], -1.0), 1.0)
            i_e = _nearest(math.asin(s) * _RAD_TO_DEG, elevations)
            i_a = 0
            if use_azimuth:
                across = dx * c_axis[0] + dy * c_axis[1] + dz * c_axis[2]
                along = dx * h_axis[0] + dy * h_axis[1] + dz * h_axis[2]
                i_a = _nearest(math.atan2(across, along) * _RAD_TO_DEG, azimuths)
            layer = (i_a * n_elev + i_e) * n_phases + phase % n_phases
        start_out[k, 0] = p0x
        start_out[k, 1] = p0y
        start_out[k, 2] = p0z
        end_out[k, 0] = p1x
        end_out[k, 1] = p1y
        end_out[k, 2] = p1z
        radius_out[k] = 0.5e-3 * diameter_mm[i]
        weight_out[k] = weight
        layer_out[k] = layer
        k += 1
    return k
