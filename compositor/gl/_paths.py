"""Continuous motion blur of sub-sampled droplets: capsules, and sub-pixel energy along the path.

A droplet's exposure is the polyline through its S sub-frame positions
(:func:`compositor.gl._prep.droplet_segments`: sample k stands for the k-th of S equal time
slots; between two valid samples the droplet spends 1/S of the exposure, the half slots at
the ends of a run extend it linearly, an isolated sample is a static disc for its slot). Each
such segment is drawn one of two ways:

* a segment whose disc is drawn at least :data:`MIN_SPLAT_RADIUS_PX` wide at its far end
  (``min(fx, fy) r / max(z0, z1)``, the capsule shader's test) is a capsule: the exact
  tau/T coverage of the moving disc (``Renderer._draw_segments``);
* a smaller one is **deposited along its projected path** into the one-channel point-energy
  map: the segment is cut into ``n = max(1, ceil(L / PATH_STEP_PX))`` equal pieces in time
  (L its projected length [px]); piece j carries ``e_j = 4 w_seg r_x r_y / n`` with
  ``r_x = fx r / z_j``, ``r_y = fy r / z_j`` at its mid-time depth z_j (the energy the sprite
  pass gives a sub-pixel splat, see :func:`compositor.gl._prep.split_splats`, so the total is
  today's samples' to the depth change along the segment), and that energy is shared among the
  four pixels around the piece's projected mid point with bilinear (tent) weights; a pixel
  whose scene depth is in front of the piece gets nothing (the fragment test, per pixel, so
  no energy bleeds onto a nearer surface). Pieces in front of the near plane are dropped.

Why a tent and 0.5 px: a point moving across pixels deposited with the box filter (all its
energy in the pixel that holds it) gives a trail whose pixels get the path's length inside
them, from 0 (a corner clipped) to sqrt(2): a speckled line for any slope but 0 and 45 deg.
The tent of width one pixel is the sensor's reconstruction filter of the point, and tents
spaced at most half a pixel sum along the path to a constant within a few percent, so a
trail's intensity along it is flat. A static sub-pixel droplet shares its energy between the
up to four pixels around it (by its sub-pixel position) instead of one.

The numba kernel :func:`deposit_paths` does both in one pass over the (S, N) positions with
no per-segment arrays (1.4 M droplets x 8 sub-frames at 1080p); :func:`deposit_paths_numpy`
is its reference, built from ``droplet_segments`` and vectorised numpy, for the tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._prep import MIN_SPLAT_RADIUS_PX, NEAR_PLANE_M, droplet_segments

#: Largest spacing of the energy pieces along a sub-pixel droplet's projected path [px]
#: (see the module docstring: tents at <= 0.5 px spacing sum to a flat trail).
PATH_STEP_PX: float = 0.5

#: Image area over which a weighted (thinned) sub-pixel droplet's energy is spread, per unit of
#: weight [px^2] (issue 15 §1). A splash kept with weight w stands for w splashes; all its
#: droplets start at one point, so drawn at their own place its w-fold energy lands on the few
#: pixels of one splash and saturates them, and the alpha clamp loses what the weight keeps.
#: Spread over w x this area (a disc), it lands where the w splashes it stands for would have
#: been, had they been about one per pixel: an assumption (on the sample street at 640x360 and
#: 25 mm/h, ~55k splashes are alive over ~100k pixels of ground, ~0.5 per pixel), which sets
#: only how smooth the far splash haze is, never its energy. A droplet whose disc would be
#: at most a pixel in radius (w <= pi / this) is not spread.
SPREAD_AREA_PER_WEIGHT_PX2: float = 1.0

#: A spread droplet's energy goes only to pixels whose scene depth z_s satisfies
#: z <= z_s <= this x z (z the droplet's depth): not in front of it (the depth test) and on the
#: surface it flies over, not the far background or the sky beyond a depth edge (no halo).
#: Splash droplets fly within centimetres of their surface; seen at a grazing 0.075 rad (20 m
#: from a camera 1.5 m above a road) a droplet 10 cm up has the road 7 % behind it.
SPREAD_DEPTH_RATIO: float = 1.5


@njit(cache=True, nogil=True)
def _seg_is_small(za, zb, radius, f_min, r_min):
    return f_min * radius / max(za, zb) < r_min


@njit(cache=True, nogil=True)
def _deposit_spread(energy, scene_z, x, y, z, e, rho, depth_ratio):
    """Spread e uniformly over the eligible pixels whose centres lie within rho of the point
    (x, y) (pixel coordinates - 0.5, so pixel centres are integers). Returns True when done
    (also when the pixel holding the point is occluded: the energy is hidden), False when no
    other pixel is eligible (the caller deposits it with the tent)."""
    h, wd = energy.shape
    col0 = int(math.floor(x + 0.5))
    row0 = int(math.floor(y + 0.5))
    if col0 < 0 or col0 >= wd or row0 < 0 or row0 >= h:
        return False
    if z > scene_z[row0, col0]:
        return True
    reach = int(math.ceil(rho))
    rho2 = rho * rho
    z_hi = z * depth_ratio
    count = 0
    for row in range(max(0, row0 - reach), min(h, row0 + reach + 1)):
        for col in range(max(0, col0 - reach), min(wd, col0 + reach + 1)):
            if (col - x) * (col - x) + (row - y) * (row - y) <= rho2:
                zs = scene_z[row, col]
                if zs >= z and zs <= z_hi:
                    count += 1
    if count <= 1:
        return False
    share = e / count
    for row in range(max(0, row0 - reach), min(h, row0 + reach + 1)):
        for col in range(max(0, col0 - reach), min(wd, col0 + reach + 1)):
            if (col - x) * (col - x) + (row - y) * (row - y) <= rho2:
                zs = scene_z[row, col]
                if zs >= z and zs <= z_hi:
                    energy[row, col] += share
    return True


@njit(cache=True, nogil=True)
def _deposit_segment(energy, scene_z, a, b, radius, w_seg, rho, fx, fy, cx, cy, near, step, depth_ratio):
    h, wd = energy.shape
    za, zb = a[2], b[2]
    if max(za, zb) < near:
        return
    # projected length (at the clipped ends' depths, for the piece count only)
    zpa, zpb = max(za, near), max(zb, near)
    dx = fx * b[0] / zpb - fx * a[0] / zpa
    dy = fy * b[1] / zpb - fy * a[1] / zpa
    if rho > 1.0:
        step = max(step, 0.5 * rho)  # a wide disc needs no finer pieces
    n = max(1, int(math.ceil(math.sqrt(dx * dx + dy * dy) / step)))
    e0 = 4.0 * w_seg * fx * fy * radius * radius / n
    for j in range(n):
        t = (j + 0.5) / n
        z = za + t * (zb - za)
        if z < near:
            continue
        x = fx * (a[0] + t * (b[0] - a[0])) / z + cx - 0.5
        y = fy * (a[1] + t * (b[1] - a[1])) / z + cy - 0.5
        if not (x > -1.0 and x < wd and y > -1.0 and y < h):
            continue
        e = e0 / (z * z)
        if rho > 1.0 and _deposit_spread(energy, scene_z, x, y, z, e, rho, depth_ratio):
            continue
        i0 = int(math.floor(x))
        j0 = int(math.floor(y))
        tx = x - i0
        ty = y - j0
        for dj in range(2):
            row = j0 + dj
            if row < 0 or row >= h:
                continue
            wy = ty if dj else 1.0 - ty
            for di in range(2):
                col = i0 + di
                if col < 0 or col >= wd:
                    continue
                if z > scene_z[row, col]:
                    continue
                wx = tx if di else 1.0 - tx
                energy[row, col] += e * wx * wy


@njit(cache=True, nogil=True)
def _walk(
    pos, radius, weight, fx, fy, cx, cy, scene_z, near, r_min, step, area, depth_ratio, energy, out, fill
):
    """One pass over (S, N, 3) positions: deposit the small segments, count (fill=False) or
    write (fill=True) the large ones into out (M, 8): start xyz, end xyz, radius, weight."""
    n_sub, n = pos.shape[0], pos.shape[1]
    f_min = min(fx, fy)
    inv_s = 1.0 / n_sub
    a = np.empty(3)
    b = np.empty(3)
    m = 0
    for i in range(n):
        r = float(radius[i])
        w = float(weight[i])
        if not (r > 0.0 and r < np.inf and w > 0.0 and w < np.inf):
            continue
        rho = math.sqrt(w * area / math.pi)
        for k in range(n_sub):
            ok = True
            for c in range(3):
                if not np.isfinite(pos[k, i, c]):
                    ok = False
            if not ok:
                continue
            prev_ok = k > 0
            if prev_ok:
                for c in range(3):
                    if not np.isfinite(pos[k - 1, i, c]):
                        prev_ok = False
            next_ok = k + 1 < n_sub
            if next_ok:
                for c in range(3):
                    if not np.isfinite(pos[k + 1, i, c]):
                        next_ok = False
            # the segments this sample starts (droplet_segments' four cases, same order of
            # shares: interior, head extension, tail extension, isolated)
            for case in range(4):
                if case == 0:
                    if not next_ok:
                        continue
                    for c in range(3):
                        a[c] = pos[k, i, c]
                        b[c] = pos[k + 1, i, c]
                    share = inv_s
                elif case == 1:
                    if prev_ok or not next_ok:
                        continue
                    for c in range(3):
                        p = float(pos[k, i, c])
                        a[c] = p - 0.5 * (float(pos[k + 1, i, c]) - p)
                        b[c] = p
                    share = 0.5 * inv_s
                elif case == 2:
                    if not prev_ok or next_ok:
                        continue
                    for c in range(3):
                        p = float(pos[k, i, c])
                        a[c] = p
                        b[c] = p + 0.5 * (p - float(pos[k - 1, i, c]))
                    share = 0.5 * inv_s
                else:
                    if prev_ok or next_ok:
                        continue
                    for c in range(3):
                        a[c] = pos[k, i, c]
                        b[c] = pos[k, i, c]
                    share = inv_s
                if max(a[2], b[2]) < near:
                    continue
                if _seg_is_small(a[2], b[2], r, f_min, r_min):
                    if fill:
                        _deposit_segment(
                            energy, scene_z, a, b, r, w * share, rho, fx, fy, cx, cy, near, step, depth_ratio
                        )
                else:
                    if fill:
                        for c in range(3):
                            out[m, c] = a[c]
                            out[m, 3 + c] = b[c]
                        out[m, 6] = r
                        out[m, 7] = w * share
                    m += 1
    return m


def deposit_paths(
    positions_cam_m: np.ndarray,
    radius_m: np.ndarray,
    weight: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    scene_z: np.ndarray,
    near_m: float = NEAR_PLANE_M,
    step_px: float = PATH_STEP_PX,
    spread_area_px2: float = SPREAD_AREA_PER_WEIGHT_PX2,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Split a droplet exposure into capsules and the point energies of sub-pixel paths (numba).

    Parameters
    ----------
    positions_cam_m : (S, N, 3) ndarray
        Droplet centres at the sub-frame times [m]; NaN where absent.
    radius_m, weight : (N,) ndarray
        Droplet radius [m] and level-of-detail weight.
    fx, fy, cx, cy : float
        Intrinsics [px].
    scene_z : (H, W) ndarray
        Scene planar depth, "no surface" as a huge value [m].
    near_m : float
    step_px : float
        Largest spacing of the energy pieces along a path [px].
    spread_area_px2 : float
        :data:`SPREAD_AREA_PER_WEIGHT_PX2` (0: weighted droplets are not spread).

    Returns
    -------
    (start, end, radius, weight) : (M, 3), (M, 3), (M,), (M,) float64
        The segments drawn as capsules (weights include their share of the exposure), in
        droplet-major order.
    energy : (H, W) float32
        Point energy of each pixel (a layer gets ``energy * sprite_mean_rgba``).
    """
    pos = np.asarray(positions_cam_m)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"positions_cam_m must be (S, N, 3), got {pos.shape}")
    n = pos.shape[1]
    radius = np.ascontiguousarray(np.broadcast_to(np.asarray(radius_m, np.float64).reshape(-1), (n,)))
    w = np.ascontiguousarray(np.broadcast_to(np.asarray(weight, np.float64).reshape(-1), (n,)))
    sz = np.ascontiguousarray(scene_z, np.float64)
    energy = np.zeros(sz.shape, np.float64)
    args = (
        float(fx),
        float(fy),
        float(cx),
        float(cy),
        sz,
        float(near_m),
        MIN_SPLAT_RADIUS_PX,
        float(step_px),
        float(spread_area_px2),
        SPREAD_DEPTH_RATIO,
    )
    pos = np.ascontiguousarray(pos)
    empty = np.zeros((0, 8))
    m = _walk(pos, radius, w, *args, energy, empty, False)
    out = np.empty((m, 8))
    _walk(pos, radius, w, *args, energy, out, True)
    return (out[:, 0:3], out[:, 3:6], out[:, 6], out[:, 7]), energy.astype(np.float32)


def deposit_paths_numpy(
    positions_cam_m: np.ndarray,
    radius_m: np.ndarray,
    weight: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    scene_z: np.ndarray,
    near_m: float = NEAR_PLANE_M,
    step_px: float = PATH_STEP_PX,
    spread_area_px2: float = SPREAD_AREA_PER_WEIGHT_PX2,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Reference of :func:`deposit_paths` (same arguments and results; segments in
    :func:`droplet_segments` order), written from the module docstring in numpy (the spread
    pieces one at a time: for small test scenes)."""
    pos = np.asarray(positions_cam_m, np.float64)
    n_drop = pos.shape[1]
    start, end, radius, w = droplet_segments(pos, radius_m, weight)
    share = droplet_segments(pos, radius_m, np.ones(n_drop))[3]
    w_droplet = np.where(share > 0, w / np.where(share > 0, share, 1.0), 0.0)
    ok = (radius > 0) & np.isfinite(radius) & (w > 0) & np.isfinite(w)
    ok &= np.maximum(start[:, 2], end[:, 2]) >= near_m
    start, end, radius, w, w_droplet = start[ok], end[ok], radius[ok], w[ok], w_droplet[ok]
    z_far = np.maximum(start[:, 2], end[:, 2])
    small = min(fx, fy) * radius / z_far < MIN_SPLAT_RADIUS_PX
    h, wd = scene_z.shape
    energy = np.zeros((h, wd))
    a, b, r, ws = start[small], end[small], radius[small], w[small]
    rho = np.sqrt(w_droplet[small] * spread_area_px2 / np.pi)
    za, zb = np.maximum(a[:, 2], near_m), np.maximum(b[:, 2], near_m)
    length = np.hypot(fx * (b[:, 0] / zb - a[:, 0] / za), fy * (b[:, 1] / zb - a[:, 1] / za))
    step = np.where(rho > 1.0, np.maximum(step_px, 0.5 * rho), step_px)
    n = np.maximum(1, np.ceil(length / step)).astype(np.int64)
    seg = np.repeat(np.arange(n.size), n)
    j = np.arange(seg.size) - np.repeat(np.cumsum(n) - n, n)
    t = (j + 0.5) / n[seg]
    p = a[seg] + t[:, None] * (b[seg] - a[seg])
    z = p[:, 2]
    x = fx * p[:, 0] / np.where(z > 0, z, 1.0) + cx - 0.5
    y = fy * p[:, 1] / np.where(z > 0, z, 1.0) + cy - 0.5
    keep = (z >= near_m) & (x > -1.0) & (x < wd) & (y > -1.0) & (y < h)
    p, z, seg, x, y = p[keep], z[keep], seg[keep], x[keep], y[keep]
    e = 4.0 * ws[seg] * (fx * r[seg] / z) * (fy * r[seg] / z) / n[seg]
    tent = np.ones(seg.size, bool)
    rows, cols = np.mgrid[0:h, 0:wd]
    for q in np.flatnonzero(rho[seg] > 1.0):
        col0, row0 = int(np.floor(x[q] + 0.5)), int(np.floor(y[q] + 0.5))
        if not (0 <= col0 < wd and 0 <= row0 < h):
            continue
        if z[q] > scene_z[row0, col0]:
            tent[q] = False  # hidden
            continue
        disc = (cols - x[q]) ** 2 + (rows - y[q]) ** 2 <= rho[seg[q]] ** 2
        eligible = disc & (scene_z >= z[q]) & (scene_z <= z[q] * SPREAD_DEPTH_RATIO)
        count = int(eligible.sum())
        if count > 1:
            energy[eligible] += e[q] / count
            tent[q] = False
    x, y, z, e = x[tent], y[tent], z[tent], e[tent]
    i0, j0 = np.floor(x), np.floor(y)
    tx, ty = x - i0, y - j0
    for dj in (0, 1):
        for di in (0, 1):
            col, row = (i0 + di).astype(np.int64), (j0 + dj).astype(np.int64)
            inside = (col >= 0) & (col < wd) & (row >= 0) & (row < h)
            wgt = (tx if di else 1 - tx) * (ty if dj else 1 - ty)
            c, rr = col[inside], row[inside]
            vis = z[inside] <= scene_z[rr, c]
            np.add.at(energy, (rr[vis], c[vis]), (e * wgt)[inside][vis])
    big = ~small
    return (start[big], end[big], radius[big], w[big]), energy.astype(np.float32)
