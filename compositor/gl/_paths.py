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

Thinned splashes (issue 15 §1). A splash the level of detail keeps with weight w stands for w
splashes. Drawn in one place, its droplets (all from one impact point) put w times one splash's
energy on a few pixels, which saturate, and the alpha clamp loses what the weight keeps. A sub-
pixel droplet of weight w > SPLASH_COPY_WEIGHT is therefore drawn away from its splash, with
its continuous path and weight: moved by a pixel offset uniform in a disc of area ``w
SPREAD_AREA_PER_WEIGHT_PX2`` (radius at most ``MAX_SPREAD_RADIUS_PX``) around it (a
deterministic hash of the droplet's key and its copy slot), where the scene depth says the
same surface is (:data:`SPREAD_DEPTH_RATIO`; up to :data:`_COPY_TRIES` offsets, else in place).
Where the droplet alone would still saturate its pixels (weights ~10^3 at 1080p and 100 mm/h)
it is drawn in ``k`` parts of energy 1/k, each at its own slot ``j < k <= MAX_DROPLET_PARTS``
over a disc k times larger (:data:`PART_PEAK_ALPHA`, :func:`droplet_parts`).
So the pass holds the kept droplets scattered as the w splashes they stand for would be: the
same energy, not piled up, sparkle rather than a smooth disc (which reads as a blob). Each
droplet is scattered on its own (a far splash's shape is below a pixel); grouping a splash's
droplets into ceil(w / 8) copies, as the first version did, left 8 splashes' droplets at each
copy's impact point, which at 1080p and 100 mm/h saturated 0.3 % of the frame. A moved piece
keeps exactly the energy the droplet shows in place: its tent is depth-tested where the droplet
is, and that visible energy is put on the moved tent's pixels of the same surface (``z <= z_s
<= SPREAD_DEPTH_RATIO z``), what the moved tent cannot place staying in place
(``_tent_on_surface``). Testing the depth at the moved position instead lost 0.7 % of the
street's splash energy (droplets falling back onto their surface, moved to where it is nearer).

The numba kernel :func:`deposit_paths` does both in one pass over the (S, N) positions with
no per-segment arrays (1.4 M droplets x 8 sub-frames at 1080p); :func:`deposit_paths_numpy`
is its reference, built from ``droplet_segments`` and vectorised numpy, for the tests.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .. import _buffers
from .._numba import njit, njit_inline, stable_key_order
from ._prep import MIN_SPLAT_RADIUS_PX, NEAR_PLANE_M, droplet_segments

#: Largest spacing of the energy pieces along a sub-pixel droplet's projected path [px]
#: (see the module docstring: tents at <= 0.5 px spacing sum to a flat trail).
PATH_STEP_PX: float = 0.5

#: Weight above which a splash droplet is drawn away from its splash (issue 15 §1, module
#: docstring); a lighter one (w <= 8: at most 8 splashes' droplets on one impact point) is
#: drawn in place. The first version grouped a splash's droplets into ceil(w / this) copies;
#: measured then on the 640x360 street (frame 11, 56k droplets) the clamp took 6.3 % of the
#: point energy in place, 1.5 % with 8, 1.0 % with 2.
SPLASH_COPY_WEIGHT: float = 8.0

#: Peak alpha one drawn part of a thinned droplet may add to a pixel [1] (issue 15 §1). A
#: droplet of a splash kept with weight w carries w droplets' energy; at 1080p and 100 mm/h
#: (weights ~10^3, droplets 3x wider than at 640x360) one such droplet alone puts several
#: units of alpha on its pixels, which the clamp loses (7 % of the pass). A thinned droplet
#: whose energy per pixel of its path, ``E / max(1, L)`` (E its deposited energy, L its
#: projected path length [px]), exceeds this is drawn as ``k = ceil(E / max(1, L) / this)``
#: parts of energy E / k, each at its own copy position (up to :data:`MAX_DROPLET_PARTS`).
#: Measured on the 1080p street at 100 mm/h (frame 11): the point energies lose 0.52 % to
#: the clamp and saturate 0.078 % of the frame with 0.25, 0.31 % and 0.041 % with 0.1 (the
#: deposit 0.56-0.80 s and 0.82-0.94 s; 0.52-0.54 s both at 25 mm/h, 0.34 s in place).
PART_PEAK_ALPHA: float = 0.1

#: Most parts one thinned droplet is drawn as (bounds the deposit's cost).
MAX_DROPLET_PARTS: int = 32

#: Image area per unit of weight over which the copies of a thinned splash are scattered
#: [px^2]. An assumption, which sets only where the copies fall, never the energy: the w
#: splashes a kept one stands for are spread over the band of the surface where splashes are
#: this small. With 1 px^2 (about one splash per pixel, the density of the 640x360 street at
#: 25 mm/h) the 13 copies of a weight-100 splash formed a sparkling cluster ~11 px wide that
#: reads as a soft blob on the road at 1:1; with 16 px^2 they are separate sparkles (the
#: street's splash alpha unchanged to 0.1 %).
SPREAD_AREA_PER_WEIGHT_PX2: float = 16.0

#: Largest radius of the disc a thinned splash's copies are scattered over [px]: bounds how
#: far a copy moves (the weights ~10^3 of 1080p at 100 mm/h, with parts, would give ~400 px).
MAX_SPREAD_RADIUS_PX: float = 64.0

#: A copy lands only where the scene depth z_s satisfies z <= z_s <= this x z (z the
#: droplet's depth at its first sample): on the surface its splash is on, not in front of a
#: nearer one, the far background or the sky beyond a depth edge (no halo). Splash droplets
#: fly within centimetres of their surface; seen at a grazing 0.075 rad (20 m from a camera
#: 1.5 m above a road) a droplet 10 cm up has the road 7 % behind it. Up to
#: :data:`_COPY_TRIES` offsets are tried, then the copy stays at the splash.
SPREAD_DEPTH_RATIO: float = 1.5
_COPY_TRIES = 4

_GOLDEN = 0x9E3779B97F4A7C15
_MIX1 = 0xBF58476D1CE4E5B9
_MIX2 = 0x94D049BB133111EB
_U64 = (1 << 64) - 1


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of uint64 keys (numpy, wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = np.asarray(x, np.uint64) + np.uint64(_GOLDEN)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(_MIX1)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(_MIX2)
        return z ^ (z >> np.uint64(31))


@njit_inline
def _mix(x):
    z = x + np.uint64(_GOLDEN)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_MIX1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_MIX2)
    return z ^ (z >> np.uint64(31))


@njit_inline
def _copy_offset(splash, copy, attempt, radius_px):
    """Offset [px] of copy ``copy`` (try ``attempt``) of a splash: uniform in the disc."""
    key = np.uint64(splash) * np.uint64(1_000_003) + np.uint64(copy * 8 + attempt)
    u1 = float(_mix(key) >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    u2 = float(_mix(key ^ np.uint64(_MIX2)) >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    rho = radius_px * math.sqrt(u1)
    return rho * math.cos(2.0 * math.pi * u2), rho * math.sin(2.0 * math.pi * u2)


def copy_offsets_numpy(splash: int, copies, radius_px: float) -> np.ndarray:
    """(C, _COPY_TRIES, 2) candidate offsets [px] of a thinned splash's copies (numpy):
    copies 0..copies-1 for an int, else the copy indices given."""
    index = np.arange(copies) if np.ndim(copies) == 0 else np.asarray(copies, np.int64)
    j, t = np.meshgrid(index, np.arange(_COPY_TRIES), indexing="ij")
    with np.errstate(over="ignore"):
        key = np.uint64(splash) * np.uint64(1_000_003) + (j * 8 + t).astype(np.uint64)
    u1 = (splitmix64(key) >> np.uint64(11)).astype(np.float64) / 9007199254740992.0
    u2 = (splitmix64(key ^ np.uint64(_MIX2)) >> np.uint64(11)).astype(np.float64) / 9007199254740992.0
    rho = radius_px * np.sqrt(u1)
    return np.stack([rho * np.cos(2 * np.pi * u2), rho * np.sin(2 * np.pi * u2)], -1)


@njit_inline
def _pieces_into(ax, ay, az, bx, by, bz, e_seg, fx, fy, cx, cy, near, n, buf, count):
    """Write the n energy pieces of segment a -> b (x, y [px, pixel centres at integers], z,
    e) into buf[count:count + n] (the caller made room); returns the new count. ``e_seg`` is
    ``4 w_seg fx fy r^2``; piece j sits at t = (j + 1/2) / n with e_seg / (n z^2)."""
    e0 = e_seg / n
    dx, dy, dz = bx - ax, by - ay, bz - az
    for j in range(n):
        t = (j + 0.5) / n
        z = az + t * dz
        if z < near:
            continue
        inv = 1.0 / z
        buf[count, 0] = fx * (ax + t * dx) * inv + cx - 0.5
        buf[count, 1] = fy * (ay + t * dy) * inv + cy - 0.5
        buf[count, 2] = z
        buf[count, 3] = e0 * inv * inv
        count += 1
    return count


@njit_inline
def _tent(energy, scene_z, x, y, z, e):
    """e shared among the four pixels around (x, y) by bilinear weights, depth-tested."""
    h, wd = energy.shape
    if not (x > -1.0 and x < wd and y > -1.0 and y < h):
        return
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


@njit_inline
def _visible_weight(scene_z, x, y, z):
    """Sum of the tent weights at (x, y) of the pixels where a piece at depth z is visible."""
    h, wd = scene_z.shape
    vis = 0.0
    if not (x > -1.0 and x < wd and y > -1.0 and y < h):
        return vis
    i0 = int(math.floor(x))
    j0 = int(math.floor(y))
    tx = x - i0
    ty = y - j0
    for dj in range(2):
        row = j0 + dj
        if row < 0 or row >= h:
            continue
        for di in range(2):
            col = i0 + di
            if 0 <= col < wd and z <= scene_z[row, col]:
                vis += (ty if dj else 1.0 - ty) * (tx if di else 1.0 - tx)
    return vis


@njit_inline
def _tent_on_surface(energy, scene_z, x, y, z, e, depth_ratio):
    """e shared by bilinear weights among the pixels around (x, y) of the surface at depth z
    (z <= z_s <= depth_ratio z); returns the share of the tent that found no such pixel."""
    h, wd = scene_z.shape
    i1 = int(math.floor(x))
    j1 = int(math.floor(y))
    sx = x - i1
    sy = y - j1
    placed = 0.0
    for dj in range(2):
        row = j1 + dj
        if row < 0 or row >= h:
            continue
        wy = sy if dj else 1.0 - sy
        for di in range(2):
            col = i1 + di
            if col < 0 or col >= wd:
                continue
            zs = scene_z[row, col]
            if z <= zs and zs <= depth_ratio * z:
                wgt = wy * (sx if di else 1.0 - sx)
                energy[row, col] += e * wgt
                placed += wgt
    return 1.0 - placed


@njit_inline
def _offset(x, y, z, splash, copy, radius_px, scene_z, depth_ratio):
    """The offset [px] of copy ``copy`` of splash ``splash`` for a droplet first seen at
    pixel (x, y) and depth z: the first of _COPY_TRIES candidates where the scene depth says
    the same surface is, else (0, 0)."""
    h, wd = scene_z.shape
    for attempt in range(_COPY_TRIES):
        ox, oy = _copy_offset(splash, copy, attempt, radius_px)
        col = int(math.floor(x + ox))
        row = int(math.floor(y + oy))
        if 0 <= col < wd and 0 <= row < h:
            zs = scene_z[row, col]
            if zs >= z and zs <= z * depth_ratio:
                return ox, oy
    return 0.0, 0.0


#: Tiles the droplets are visited in [px]: rows of this many pixels, then columns of
#: :data:`_ORDER_TILE_COLS_PX`. The deposit's cost is memory traffic (the energy and depth
#: arrays are 16 MB each at 1080p): in the simulator's order (splash by splash, birth frame by
#: birth frame, i.e. ~15 sweeps over the image) each droplet's tents miss the cache; visited
#: tile by tile they hit it (measured, 1080p street, 25 mm/h: 0.28 -> 0.23 s). Only the order
#: of the sums changes (rounding), never what is added where.
_ORDER_TILE_ROWS_PX = 8
_ORDER_TILE_COLS_PX = 64


@njit
def _tile_order(pos, fx, fy, cx, cy, near, height, width):
    """Droplet indices sorted (stably, counting sort) by the image tile of their first sample
    in front of the near plane (droplets with none first)."""
    n_sub, n = pos.shape[0], pos.shape[1]
    n_cols = width // _ORDER_TILE_COLS_PX + 1
    n_keys = (height // _ORDER_TILE_ROWS_PX + 1) * n_cols + 1
    key = np.zeros(n, np.int64)
    for i in range(n):
        for k in range(n_sub):
            x, y, z = pos[k, i, 0], pos[k, i, 1], pos[k, i, 2]
            if np.isfinite(x) and np.isfinite(y) and np.isfinite(z) and z >= near:
                col = min(max(int((fx * x / z + cx) // _ORDER_TILE_COLS_PX), 0), n_cols - 1)
                row = min(max(int((fy * y / z + cy) // _ORDER_TILE_ROWS_PX), 0), n_keys // n_cols - 1)
                key[i] = 1 + row * n_cols + col
                break
    return stable_key_order(key, n_keys)


@njit
def _in_order(pos, order, radius, weight, splash_id, out_pos, out_radius, out_weight, out_key):
    """Write the droplets ``order`` of (S, N, 3) positions and (N,) radius, weight and key
    into (N, S, 3) droplet-major ``out_pos`` and (N,) ``out_radius``, ``out_weight``,
    ``out_key``, in that order: what :func:`_walk` reads, laid out as it reads it.

    In the tile order the (S, N, 3) layout puts a droplet's S samples 12 N bytes apart (3 MB
    at 1080p) and the next droplet anywhere else: ~11 cache misses a droplet, each waited on
    inside the walk's long loop body. This loop does nothing but the loads, so the core keeps
    many misses in flight (docs/performance.md, "Issue 17, instruction-level profiles").
    """
    n_sub = pos.shape[0]
    for j in range(order.size):
        i = order[j]
        for k in range(n_sub):
            out_pos[j, k, 0] = pos[k, i, 0]
            out_pos[j, k, 1] = pos[k, i, 1]
            out_pos[j, k, 2] = pos[k, i, 2]
        out_radius[j] = radius[i]
        out_weight[j] = weight[i]
        out_key[j] = splash_id[i]


def droplet_parts(energy: float, path_px: float) -> int:
    """How many parts a thinned droplet is drawn as (:data:`PART_PEAK_ALPHA`)."""
    return int(min(MAX_DROPLET_PARTS, max(1, math.ceil(energy / max(1.0, path_px) / PART_PEAK_ALPHA))))


@njit
def _walk(pos, order, radius, weight, splash_id, fx, fy, cx, cy, scene_z, near, r_min, step, area,
          depth_ratio, copy_weight, part_peak, max_parts, max_radius, energy):  # fmt: skip
    """One pass over the droplets ``order`` of (N, S, 3) positions (droplet-major,
    :func:`_in_order`): deposit their small segments (each thinned droplet's parts) into
    energy; returns the large ones (M, 8): start xyz, end xyz, radius, weight.

    Per droplet: its S samples are read once into locals; its pieces go into one reused
    buffer (with, for a thinned droplet, the share of each piece's in-place tent that is
    visible, computed once for all its parts). What a thinned droplet's parts cannot place
    where they moved is summed per piece and put in place once (the module docstring's rule).
    """
    n_sub = pos.shape[1]
    f_min = min(fx, fy)
    inv_s = 1.0 / n_sub
    px = np.empty(n_sub)
    py = np.empty(n_sub)
    pz = np.empty(n_sub)
    ok = np.zeros(n_sub, np.bool_)
    qx = np.empty(n_sub)
    qy = np.empty(n_sub)
    pieces = np.empty((1024, 6))  # x, y, z, e, visible share, energy kept in place
    out = np.empty((64, 8))
    m = 0
    for i in order:
        r = float(radius[i])
        w = float(weight[i])
        if not (r > 0.0 and r < np.inf and w > 0.0 and w < np.inf):
            continue
        k0 = -1  # first finite sample in front of the near plane
        for k in range(n_sub):
            px[k] = pos[i, k, 0]
            py[k] = pos[i, k, 1]
            pz[k] = pos[i, k, 2]
            ok[k] = np.isfinite(px[k]) and np.isfinite(py[k]) and np.isfinite(pz[k])
            if k0 < 0 and ok[k] and pz[k] >= near:
                k0 = k
            # its image position at the near-clipped depth, which the piece counts of the one
            # or two segments it ends take (the same divisions, made once)
            zc = max(pz[k], near)
            qx[k] = fx * px[k] / zc
            qy[k] = fy * py[k] / zc
        e_r = 4.0 * w * fx * fy * r * r
        # The droplet's segments into pieces. The buffer is never replaced inside this loop (a
        # replaced array is reference-counted at every use: ~8 % of the walk); a droplet whose
        # pieces do not fit is counted, given a buffer twice its need, and done again from the
        # start (its capsule rows too: m goes back).
        m0 = m
        for _attempt in range(2):
            n_pieces = 0
            need = 0  # pieces the segments ask for (>= n_pieces: some fall before the near plane)
            for k in range(n_sub):
                if not ok[k]:
                    continue
                prev_ok = k > 0 and ok[k - 1]
                next_ok = k + 1 < n_sub and ok[k + 1]
                # the segments this sample starts (droplet_segments' four cases, same shares:
                # interior, head extension, tail extension, isolated)
                for case in range(4):
                    a_k = k  # the sample each end is (-1: an extension's end)
                    b_k = k
                    if case == 0:
                        if not next_ok:
                            continue
                        ax, ay, az = px[k], py[k], pz[k]
                        bx, by, bz = px[k + 1], py[k + 1], pz[k + 1]
                        b_k = k + 1
                        share = inv_s
                    elif case == 1:
                        if prev_ok or not next_ok:
                            continue
                        bx, by, bz = px[k], py[k], pz[k]
                        ax = bx - 0.5 * (px[k + 1] - bx)
                        ay = by - 0.5 * (py[k + 1] - by)
                        az = bz - 0.5 * (pz[k + 1] - bz)
                        a_k = -1
                        share = 0.5 * inv_s
                    elif case == 2:
                        if not prev_ok or next_ok:
                            continue
                        ax, ay, az = px[k], py[k], pz[k]
                        bx = ax + 0.5 * (ax - px[k - 1])
                        by = ay + 0.5 * (ay - py[k - 1])
                        bz = az + 0.5 * (az - pz[k - 1])
                        b_k = -1
                        share = 0.5 * inv_s
                    else:
                        if prev_ok or next_ok:
                            continue
                        ax, ay, az = px[k], py[k], pz[k]
                        bx, by, bz = ax, ay, az
                        share = inv_s
                    z_far = max(az, bz)
                    if z_far < near:
                        continue
                    if f_min * r / z_far >= r_min:
                        if m == out.shape[0]:
                            grown = np.empty((2 * m, 8))
                            grown[:m] = out
                            out = grown
                        out[m, 0] = ax
                        out[m, 1] = ay
                        out[m, 2] = az
                        out[m, 3] = bx
                        out[m, 4] = by
                        out[m, 5] = bz
                        out[m, 6] = r
                        out[m, 7] = w * share
                        m += 1
                        continue
                    # projected length (at the clipped ends' depths, for the piece count only)
                    qax = qx[a_k] if a_k >= 0 else fx * ax / max(az, near)
                    qay = qy[a_k] if a_k >= 0 else fy * ay / max(az, near)
                    qbx = qx[b_k] if b_k >= 0 else fx * bx / max(bz, near)
                    qby = qy[b_k] if b_k >= 0 else fy * by / max(bz, near)
                    dx = qbx - qax
                    dy = qby - qay
                    n_seg = max(1, int(math.ceil(math.sqrt(dx * dx + dy * dy) / step)))
                    need += n_seg
                    if need > pieces.shape[0]:  # no room: counted, written on the second attempt
                        continue
                    n_pieces = _pieces_into(ax, ay, az, bx, by, bz, e_r * share, fx, fy, cx, cy, near, n_seg,
                                            pieces, n_pieces)  # fmt: skip
            if need <= pieces.shape[0]:
                break
            pieces = np.empty((2 * need, 6))
            m = m0
        if n_pieces == 0:
            continue
        if w <= copy_weight:  # not thinned (or lightly): in place
            for q in range(n_pieces):
                _tent(energy, scene_z, pieces[q, 0], pieces[q, 1], pieces[q, 2], pieces[q, 3])
            continue
        # a thinned droplet: scattered on its own (its key, copy slot j), in k parts
        # when its energy per pixel of path is above part_peak
        e_tot = 0.0
        path = 0.0
        for q in range(n_pieces):
            e_tot += pieces[q, 3]
            if q:
                ddx = pieces[q, 0] - pieces[q - 1, 0]
                ddy = pieces[q, 1] - pieces[q - 1, 1]
                path += math.sqrt(ddx * ddx + ddy * ddy)
            pieces[q, 4] = _visible_weight(scene_z, pieces[q, 0], pieces[q, 1], pieces[q, 2])
            pieces[q, 5] = 0.0
        k_parts = int(min(max_parts, max(1, math.ceil(e_tot / max(1.0, path) / part_peak))))
        radius_px = min(max_radius, math.sqrt(w * area * k_parts / math.pi))
        x0 = y0 = z0 = 0.0
        if k0 >= 0:
            z0 = pz[k0]
            x0 = fx * px[k0] / z0 + cx
            y0 = fy * py[k0] / z0 + cy
        inv_k = 1.0 / k_parts
        for j in range(k_parts):
            ox = oy = 0.0
            if k0 >= 0:
                ox, oy = _offset(x0, y0, z0, splash_id[i], j, radius_px, scene_z, depth_ratio)
            if ox == 0.0 and oy == 0.0:
                for q in range(n_pieces):
                    pieces[q, 5] += pieces[q, 3] * inv_k * pieces[q, 4]
                continue
            for q in range(n_pieces):
                vis = pieces[q, 4]
                if vis <= 0.0:
                    continue
                e_vis = pieces[q, 3] * inv_k * vis
                missed = _tent_on_surface(energy, scene_z, pieces[q, 0] + ox, pieces[q, 1] + oy, pieces[q, 2],
                                          e_vis, depth_ratio)  # fmt: skip
                if missed > 0.0:
                    pieces[q, 5] += e_vis * missed
        # what stays in place: on the visible pixels of each piece's own tent, by its weights
        for q in range(n_pieces):
            vis = pieces[q, 4]
            if vis > 0.0 and pieces[q, 5] > 0.0:
                _tent(energy, scene_z, pieces[q, 0], pieces[q, 1], pieces[q, 2], pieces[q, 5] / vis)
    return out[:m]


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
    splash_id: np.ndarray | None = None,
    copy_weight: float = SPLASH_COPY_WEIGHT,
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
    splash_id : (N,) int ndarray, optional
        Each droplet's key, the same in every exposure it is drawn in
        (:meth:`DropletBatch.scatter_keys`), which places its scatter; default: its index in
        the batch.
    copy_weight : float
        :data:`SPLASH_COPY_WEIGHT` (``inf``: thinned splashes are drawn in one place).
    spread_area_px2 : float
        :data:`SPREAD_AREA_PER_WEIGHT_PX2`.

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
    ids = np.arange(n, dtype=np.int64) if splash_id is None else np.asarray(splash_id, np.int64).reshape(n)
    sz = _kernel_depth(scene_z)
    energy = np.zeros(sz.shape, np.float64)
    args = (float(fx), float(fy), float(cx), float(cy), sz, float(near_m), MIN_SPLAT_RADIUS_PX,
            float(step_px), float(spread_area_px2), SPREAD_DEPTH_RATIO,
            float(min(copy_weight, 1e300)), PART_PEAK_ALPHA,
            MAX_DROPLET_PARTS, MAX_SPREAD_RADIUS_PX)  # fmt: skip
    pos = np.ascontiguousarray(pos)
    order = _tile_order(pos, float(fx), float(fy), float(cx), float(cy), float(near_m), *sz.shape)
    # the droplets in that order, droplet-major, in recycled memory (no page faults a frame)
    n_sub = pos.shape[0]
    cols = _buffers.columns(
        n,
        [
            ("pos", pos.dtype, 3 * n_sub),
            ("radius", np.float64, 0),
            ("weight", np.float64, 0),
            ("key", np.int64, 0),
        ],
    )
    walked = cols["pos"].reshape(n, n_sub, 3)
    _in_order(pos, order, radius, w, ids, walked, cols["radius"], cols["weight"], cols["key"])
    pos, radius, w, ids = walked, cols["radius"], cols["weight"], cols["key"]
    order = np.arange(n, dtype=np.int64)
    # the tile order cut into DEPOSIT_RUNS runs, dealt in turn to DEPOSIT_THREADS threads (this
    # one and the pool's; the kernel releases the GIL), each into its own energy map: the far
    # rows, where droplets are heavily thinned and drawn in many parts, are shared out. Always
    # the same runs and the same order of the sums, so the image does not depend on the cores.
    runs = np.array_split(order, DEPOSIT_RUNS)
    shares = [np.concatenate(runs[t::DEPOSIT_THREADS]) for t in range(DEPOSIT_THREADS)]
    energies = [energy] + [np.zeros(sz.shape, np.float64) for _ in shares[1:]]
    pending = [
        _pool().submit(_walk, pos, share, radius, w, ids, *args, e)
        for share, e in zip(shares[1:], energies[1:], strict=True)
    ]
    outs = [_walk(pos, shares[0], radius, w, ids, *args, energy)] + [f.result() for f in pending]
    for e in energies[1:]:
        energy += e
    out = np.concatenate(outs) if len(outs) > 1 else outs[0]
    return (out[:, 0:3], out[:, 3:6], out[:, 6], out[:, 7]), energy.astype(np.float32)


def _kernel_depth(scene_z: np.ndarray) -> np.ndarray:
    """(H, W) the scene depth as :func:`_walk` reads it: a float32 depth (the render's occlusion
    depth) as it is, any other as float64.

    The kernels only compare the depth with float64 depths (``z > scene_z[row, col]``,
    ``zs <= depth_ratio * z``), which promotes a float32 value exactly: a float32 depth gives
    the decisions, hence the energies, of its float64 copy, without the copy (16 MB at 1080p,
    made every frame: issue 17's peak memory).
    """
    z = np.asarray(scene_z)
    return np.ascontiguousarray(z, np.float32 if z.dtype == np.float32 else np.float64)


#: Threads :func:`deposit_paths` deposits on: two, the cores of this project's reference
#: machine; fixed, with :data:`DEPOSIT_RUNS`, so that the sums (hence the image, to the last
#: bit) are the same on any machine.
DEPOSIT_THREADS: int = 2

#: Runs of the tile order dealt in turn to the threads. The cost per droplet grows with its
#: thinning (its parts), which is heaviest in the far rows: two halves of the order took
#: 1.14 s and 0.19 s on the 1080p street at 100 mm/h; 16 interleaved runs balance them.
DEPOSIT_RUNS: int = 16
_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    """The threads that deposit the shares after the first (made on first use)."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=DEPOSIT_THREADS - 1, thread_name_prefix="rainify-deposit")
    return _POOL


@dataclass
class DropletPaths:
    """One exposure's droplets split for drawing (:func:`split_droplet_paths`).

    Attributes
    ----------
    segments : (start, end, radius, weight)
        (M, 3), (M, 3), (M,), (M,) float64: the segments drawn as capsules.
    energy : (H, W) float32 or None
        Point energy of the sub-pixel paths (None where none lands).
    """

    segments: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    energy: np.ndarray | None


def defocused_batch(batch, lens):
    """``batch`` with each droplet's radius and weight through ``lens`` (a
    :class:`~compositor.gl._lens.ThinLens`, or None: unchanged), at its mean depth over the
    exposure (``ThinLens.defocused``)."""
    from .batches import DropletBatch

    if lens is None or not len(batch) or not batch.positions_cam_m.shape[0]:
        return batch
    z = batch.positions_cam_m[..., 2].astype(np.float64)
    n_valid = np.isfinite(z).sum(0)
    z_mid = np.where(n_valid > 0, np.nansum(z, 0) / np.maximum(n_valid, 1), np.nan)
    radius, weight = lens.defocused(batch.radius_m, batch.weight, z_mid)
    return DropletBatch(batch.positions_cam_m, radius, weight, batch.splash_id, batch.droplet_number)


def split_droplet_paths(batch, intrinsics, scene_z: np.ndarray, lens=None) -> DropletPaths:
    """The CPU half of the continuous droplet pass (``render_droplets(mode="analytic",
    merge_subpixel=True)``): the batch through the lens, then :func:`deposit_paths`.

    No GL: the pipeline runs it for the next frame on its prepare thread while this frame's
    GL passes run (``FrameRenderer.prepare``; the kernel releases the GIL).

    Parameters
    ----------
    batch : DropletBatch
    intrinsics : Intrinsics
    scene_z : (H, W) float32 ndarray
        The occlusion depth (:func:`compositor.gl.targets.occlusion_depth` of the frame's depth).
    lens : ThinLens or None
    """
    batch = defocused_batch(batch, lens)
    k = intrinsics
    if not len(batch) or not batch.positions_cam_m.shape[0]:
        empty = np.zeros((0, 3))
        return DropletPaths((empty, empty, np.zeros(0), np.zeros(0)), None)
    segments, energy = deposit_paths(
        batch.positions_cam_m,
        batch.radius_m,
        batch.weight,
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        scene_z,
        splash_id=batch.scatter_keys(),
    )
    return DropletPaths(segments, energy if energy.any() else None)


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
    splash_id: np.ndarray | None = None,
    copy_weight: float = SPLASH_COPY_WEIGHT,
    spread_area_px2: float = SPREAD_AREA_PER_WEIGHT_PX2,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Reference of :func:`deposit_paths` (same arguments and results; capsules in
    :func:`droplet_segments` order), written from the module docstring in plain numpy: the
    capsules from ``droplet_segments``; each droplet's sub-pixel path, one droplet at a time,
    as its pieces in time order (sample by sample: the segment to the next sample, the head
    half slot, the tail half slot, the isolated slot), a thinned droplet i scattered in k parts at
    copy slots j < k of its key."""
    pos = np.array(positions_cam_m, np.float64)
    n_sub, n = pos.shape[:2]
    rad = np.broadcast_to(np.asarray(radius_m, np.float64).reshape(-1), (n,))
    w_in = np.broadcast_to(np.asarray(weight, np.float64).reshape(-1), (n,))
    ids = np.arange(n) if splash_id is None else np.asarray(splash_id, np.int64).reshape(n)
    start, end, radius, w = droplet_segments(pos, rad, w_in)
    ok = (radius > 0) & np.isfinite(radius) & (w > 0) & np.isfinite(w)
    ok &= np.maximum(start[:, 2], end[:, 2]) >= near_m
    big = ok & (min(fx, fy) * radius / np.maximum(start[:, 2], end[:, 2]) >= MIN_SPLAT_RADIUS_PX)
    h, wd = scene_z.shape
    xs, ys, zs, es = [], [], [], []
    moved = []  # (x, y, ox, oy, z, e) of the pieces of copies drawn away from their splash
    valid = np.isfinite(pos).all(2)
    for i in range(n):
        r, wi = rad[i], w_in[i]
        if not (r > 0 and np.isfinite(r) and wi > 0 and np.isfinite(wi)):
            continue
        first = np.flatnonzero(valid[:, i] & (pos[:, i, 2] >= near_m))
        segments = []
        for k in range(n_sub):
            if not valid[k, i]:
                continue
            prev_ok = k > 0 and valid[k - 1, i]
            next_ok = k + 1 < n_sub and valid[k + 1, i]
            p = pos[k, i]
            if next_ok:
                segments.append((p, pos[k + 1, i], 1.0 / n_sub))
            if next_ok and not prev_ok:
                segments.append((p - 0.5 * (pos[k + 1, i] - p), p, 0.5 / n_sub))
            if prev_ok and not next_ok:
                segments.append((p, p + 0.5 * (p - pos[k - 1, i]), 0.5 / n_sub))
            if not prev_ok and not next_ok:
                segments.append((p, p, 1.0 / n_sub))
        px, py, pz, pe = [], [], [], []
        for a, b, share in segments:
            if max(a[2], b[2]) < near_m or min(fx, fy) * r / max(a[2], b[2]) >= MIN_SPLAT_RADIUS_PX:
                continue
            za, zb = max(a[2], near_m), max(b[2], near_m)
            length = math.hypot(fx * (b[0] / zb - a[0] / za), fy * (b[1] / zb - a[1] / za))
            n_pieces = max(1, math.ceil(length / step_px))
            t = (np.arange(n_pieces) + 0.5) / n_pieces
            pts = a[None] + t[:, None] * (b - a)[None]
            pts = pts[pts[:, 2] >= near_m]
            z = pts[:, 2]
            px.append(fx * pts[:, 0] / z + cx - 0.5)
            py.append(fy * pts[:, 1] / z + cy - 0.5)
            pz.append(z)
            pe.append(4.0 * wi * share * fx * fy * r * r / n_pieces / z**2)
        if not px:
            continue
        px, py, pz, pe = (np.concatenate(v) for v in (px, py, pz, pe))
        if wi <= copy_weight:
            xs.append(px), ys.append(py), zs.append(pz), es.append(pe)
            continue
        # thinned: droplet i scattered on its own, in k parts (part j: its key, copy slot j)
        k_parts = droplet_parts(float(pe.sum()), float(np.hypot(np.diff(px), np.diff(py)).sum()))
        radius_px = min(MAX_SPREAD_RADIUS_PX, math.sqrt(wi * spread_area_px2 * k_parts / math.pi))
        slots = np.arange(k_parts)
        cand = copy_offsets_numpy(int(ids[i]), slots, radius_px)
        for j in range(k_parts):
            offset = None
            if first.size:
                p = pos[first[0], i]
                x0, y0 = fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy
                for ox, oy in cand[j]:
                    col, row = math.floor(x0 + ox), math.floor(y0 + oy)
                    if (
                        0 <= col < wd
                        and 0 <= row < h
                        and p[2] <= scene_z[row, col] <= p[2] * SPREAD_DEPTH_RATIO
                    ):
                        offset = (ox, oy)
                        break
            if offset is None:
                xs.append(px), ys.append(py), zs.append(pz), es.append(pe / k_parts)
            else:
                moved.append((px, py, offset[0], offset[1], pz, pe / k_parts))
    energy = np.zeros((h, wd))
    if xs:
        _tent_numpy(energy, scene_z, *(np.concatenate(v) for v in (xs, ys, zs, es)))
    for x, y, ox, oy, z, e in moved:
        _moved_numpy(energy, scene_z, x, y, ox, oy, z, e)
    return (start[big], end[big], radius[big], w[big]), energy.astype(np.float32)


def _tent_weights(x, y, h, wd):
    """The four tent pixels of points (x, y): rows, cols (P, 4) int, weights (P, 4), inside (P, 4)."""
    i0, j0 = np.floor(x), np.floor(y)
    tx, ty = x - i0, y - j0
    rows, cols, wgts = [], [], []
    for dj in (0, 1):
        for di in (0, 1):
            rows.append((j0 + dj).astype(np.int64))
            cols.append((i0 + di).astype(np.int64))
            wgts.append((tx if di else 1 - tx) * (ty if dj else 1 - ty))
    rows, cols, wgts = np.stack(rows, 1), np.stack(cols, 1), np.stack(wgts, 1)
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < wd)
    return np.where(inside, rows, 0), np.where(inside, cols, 0), wgts, inside


def _moved_numpy(energy, scene_z, x, y, ox, oy, z, e) -> None:
    """Pieces of one moved copy (the kernel's moved tents, ``_tent_on_surface``, from the
    module docstring)."""
    h, wd = scene_z.shape
    r0, c0, w0, in0 = _tent_weights(x, y, h, wd)
    vis0 = in0 & (z[:, None] <= scene_z[r0, c0])
    vis = (w0 * vis0).sum(1)
    r1, c1, w1, in1 = _tent_weights(x + ox, y + oy, h, wd)
    zs1 = scene_z[r1, c1]
    ok1 = in1 & (z[:, None] <= zs1) & (zs1 <= SPREAD_DEPTH_RATIO * z[:, None])
    placed = (w1 * ok1).sum(1)
    np.add.at(energy, (r1[ok1], c1[ok1]), ((e * vis)[:, None] * w1)[ok1])
    rest = np.where(vis > 0, e * vis * (1.0 - placed), 0.0)
    share = np.where(vis0, w0, 0.0) / np.where(vis > 0, vis, 1.0)[:, None]
    np.add.at(energy, (r0[vis0], c0[vis0]), (rest[:, None] * share)[vis0])


def _tent_numpy(energy, scene_z, x, y, z, e) -> None:
    h, wd = scene_z.shape
    inside = (x > -1.0) & (x < wd) & (y > -1.0) & (y < h)
    x, y, z, e = x[inside], y[inside], z[inside], e[inside]
    i0, j0 = np.floor(x), np.floor(y)
    tx, ty = x - i0, y - j0
    for dj in (0, 1):
        for di in (0, 1):
            col, row = (i0 + di).astype(np.int64), (j0 + dj).astype(np.int64)
            ok = (col >= 0) & (col < wd) & (row >= 0) & (row < h)
            wgt = (tx if di else 1 - tx) * (ty if dj else 1 - ty)
            c, rr = col[ok], row[ok]
            vis = z[ok] <= scene_z[rr, c]
            np.add.at(energy, (rr[vis], c[vis]), (e * wgt)[ok][vis])
