"""Pure-numpy preparation of the renderer's instance data (no GL here).

* near-plane clipping of straight segments in exposure time;
* the analytic motion-blur path of a sub-sampled droplet (``droplet_segments``);
* packing of per-instance attributes into the structured arrays the shaders read.
"""

from __future__ import annotations

import numpy as np

#: Drops and droplets closer to the camera than this planar depth are not drawn [m]
#: (renderer convention, task brief E: "z < ~0.05 m are culled"). Segments that cross it
#: are clipped in time, so the part in front still gets its share of the exposure.
NEAR_PLANE_M: float = 0.05

#: Smallest projected radius a disc is drawn with [px]. Discs sampled at pixel centres
#: alias badly below about a pixel; a smaller disc is drawn with this radius and its
#: weight scaled by (r_px / r_eff)^2, which keeps its on-screen energy w * pi * r_px^2
#: (renderer convention, task brief E: "r_eff = max(r_px, ~0.75 px)").
MIN_SPLAT_RADIUS_PX: float = 0.75

#: Peak alpha a drawn weighted disc may add to one pixel [1] (issue 15 §1). A thinned far drop of
#: weight w stands for w drops: drawn at its own size it would add w times a drop's coverage to
#: its few pixels and saturate them, and the alpha clamp would lose what the weight keeps. So a
#: weighted segment is drawn wider, radius x s, weight / s^2 (the same energy, as for
#: MIN_SPLAT_RADIUS_PX), until its peak per-pixel alpha w / s^2 min(1, 2 s r_px / L) (L its
#: projected length [px]) is at most this, or at most what the same drop of weight 1 gives
#: (:func:`spread_scale`). 0.125 keeps the sum of a few overlapping spread streaks below the
#: clamp (the thinned far rain of the sample street covers ~7 % of the frame's alpha); a drop
#: of weight 1 is never widened. A heavy segment is first drawn as copies (:func:`streak_copies`)
#: of this peak; only what a copy capped at MAX_STREAK_COPIES still carries above it is widened.
MAX_SPREAD_ALPHA: float = 0.125

#: A segment whose motion relative to the pixel ray is below 1e-4 drop radii over the
#: exposure is treated as static (|B|^2 < this, in units of the drawn radius squared).
STATIC_MOTION_SQ: float = 1.0e-8

#: Per-instance attributes of a segment (streak or analytic droplet path); 44 bytes.
SEGMENT_DTYPE = np.dtype(
    [
        ("start", "<f4", (3,)),
        ("end", "<f4", (3,)),
        ("radius", "<f4"),
        ("weight", "<f4"),
        ("v0", "<f4"),
        ("v1", "<f4"),
        ("layer", "<i4"),
    ]
)
#: moderngl buffer format matching :data:`SEGMENT_DTYPE` (per instance).
SEGMENT_FORMAT = "3f 3f 1f 1f 1f 1f 1i /i"
SEGMENT_ATTRIBUTES = ("in_start", "in_end", "in_radius", "in_weight", "in_v0", "in_v1", "in_layer")

#: Per-instance attributes of a sprite splat (one droplet at one sub-frame); 20 bytes.
SPLAT_DTYPE = np.dtype([("centre", "<f4", (3,)), ("radius", "<f4"), ("weight", "<f4")])
SPLAT_FORMAT = "3f 1f 1f /i"
SPLAT_ATTRIBUTES = ("in_centre", "in_radius", "in_weight")

#: Per-vertex attributes of a water-sheet triangle; 28 bytes.
SHEET_DTYPE = np.dtype([("position", "<f4", (3,)), ("colour", "<f4", (3,)), ("alpha", "<f4")])
SHEET_FORMAT = "3f 3f 1f"
SHEET_ATTRIBUTES = ("in_position", "in_colour", "in_alpha")


def clip_segments(
    start_cam_m: np.ndarray, end_cam_m: np.ndarray, near_m: float = NEAR_PLANE_M
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Clip straight segments, parametrised by exposure time t in [0, 1], to z >= near.

    Parameters
    ----------
    start_cam_m, end_cam_m : (N, 3) ndarray
        Positions at t = 0 and t = 1 [m, camera frame].
    near_m : float
        Near-plane planar depth [m].

    Returns
    -------
    start, end : (M, 3) float64
        The clipped segments (positions at ``t_lo`` and ``t_hi``).
    t_lo, t_hi : (M,) float64
        The exposure-time interval kept, 0 <= t_lo <= t_hi <= 1.
    keep : (N,) bool
        Which input segments survive (finite, and partly in front of the near plane).
    """
    p0 = np.asarray(start_cam_m, np.float64).reshape(-1, 3)
    p1 = np.asarray(end_cam_m, np.float64).reshape(-1, 3)
    finite = np.isfinite(p0).all(1) & np.isfinite(p1).all(1)
    z0 = np.where(finite, p0[:, 2], -np.inf)
    z1 = np.where(finite, p1[:, 2], -np.inf)
    keep = finite & ((z0 >= near_m) | (z1 >= near_m))
    p0, p1, z0, z1 = p0[keep], p1[keep], z0[keep], z1[keep]
    t_lo = np.zeros(p0.shape[0])
    t_hi = np.ones(p0.shape[0])
    crossing = (z0 < near_m) | (z1 < near_m)
    if np.any(crossing):
        dz = z1[crossing] - z0[crossing]  # non-zero: exactly one end is behind the plane
        t_c = (near_m - z0[crossing]) / dz
        behind_at_start = z0[crossing] < near_m
        t_lo[crossing] = np.where(behind_at_start, t_c, 0.0)
        t_hi[crossing] = np.where(behind_at_start, 1.0, t_c)
    delta = p1 - p0
    start = p0 + t_lo[:, None] * delta
    end = p0 + t_hi[:, None] * delta
    # the clipped end lies on the plane up to rounding; pin it there so it is never behind
    start[:, 2] = np.maximum(start[:, 2], near_m)
    end[:, 2] = np.maximum(end[:, 2], near_m)
    return start, end, t_lo, t_hi, keep


def droplet_segments(
    positions_cam_m: np.ndarray, radius_m: np.ndarray, weight: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The analytic motion-blur path of sub-sampled droplets, as weighted straight segments.

    Sample k of S stands for the k-th of S equal time slots of the exposure, taken at the
    slot's centre (the same Riemann sum the "subframes" mode draws: each sample weighs
    1/S). The path through a run of consecutive valid samples is the polyline through them;
    between two samples the droplet spends 1/S of the exposure (weight w/S), and the half
    slots before the first and after the last sample of a run are the polyline extended
    linearly by half a step (weight w/(2S)). A sample with no valid neighbour is a static
    disc of weight w/S. So a run of m samples carries m/S of the exposure in both modes.

    Parameters
    ----------
    positions_cam_m : (S, N, 3) ndarray
        Droplet centres at the sub-frame times [m]; NaN where the droplet does not exist.
    radius_m, weight : (N,) ndarray
        Droplet radius [m] and level-of-detail weight.

    Returns
    -------
    start, end : (M, 3) float64
        Segment end points [m].
    radius_m, weight : (M,) float64
        Radius and weight of each segment (the weight includes its share of the exposure).
    """
    pos = np.asarray(positions_cam_m, np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"positions_cam_m must be (S, N, 3), got {pos.shape}")
    n_sub, n = pos.shape[:2]
    radius = np.broadcast_to(np.asarray(radius_m, np.float64), (n,))
    w = np.broadcast_to(np.asarray(weight, np.float64), (n,))
    valid = np.isfinite(pos).all(2)
    prev_ok = np.zeros_like(valid)
    prev_ok[1:] = valid[:-1]
    next_ok = np.zeros_like(valid)
    next_ok[:-1] = valid[1:]
    starts, ends, radii, weights = [], [], [], []

    def add(k_idx, n_idx, a, b, share):
        starts.append(a)
        ends.append(b)
        radii.append(radius[n_idx])
        weights.append(w[n_idx] * share)

    # interior segments between consecutive valid samples
    k, i = np.nonzero(valid & next_ok)
    add(k, i, pos[k, i], pos[k + 1, i], 1.0 / n_sub)
    # half-slot extension before the first sample of a run
    k, i = np.nonzero(valid & ~prev_ok & next_ok)
    p, q = pos[k, i], pos[k + 1, i]
    add(k, i, p - 0.5 * (q - p), p, 0.5 / n_sub)
    # half-slot extension after the last sample of a run
    k, i = np.nonzero(valid & prev_ok & ~next_ok)
    p, q = pos[k, i], pos[k - 1, i]
    add(k, i, p, p + 0.5 * (p - q), 0.5 / n_sub)
    # isolated samples: a static disc for the whole slot
    k, i = np.nonzero(valid & ~prev_ok & ~next_ok)
    add(k, i, pos[k, i], pos[k, i], 1.0 / n_sub)
    return (
        np.concatenate(starts).reshape(-1, 3),
        np.concatenate(ends).reshape(-1, 3),
        np.concatenate(radii),
        np.concatenate(weights),
    )


def pack_segments(
    start_cam_m: np.ndarray,
    end_cam_m: np.ndarray,
    radius_m: np.ndarray,
    weight: np.ndarray,
    layer: np.ndarray | int = 0,
    near_m: float = NEAR_PLANE_M,
) -> np.ndarray:
    """Near-clip segments and pack them as :data:`SEGMENT_DTYPE` instances.

    Segments with a non-finite end, a radius or weight that is not positive and finite,
    or entirely behind the near plane are dropped. A clipped segment keeps its share of
    the exposure in its weight (times ``t_hi - t_lo``) and the exposure times of its ends
    in ``v0``/``v1`` (the streak texture's "along" coordinate).

    Returns
    -------
    (M,) ndarray of SEGMENT_DTYPE
    """
    p0 = np.asarray(start_cam_m, np.float32).reshape(-1, 3)
    p1 = np.asarray(end_cam_m, np.float32).reshape(-1, 3)
    n = p0.shape[0]
    radius = np.broadcast_to(np.asarray(radius_m, np.float32).reshape(-1), (n,))
    w = np.broadcast_to(np.asarray(weight, np.float32).reshape(-1), (n,))
    lay = np.broadcast_to(np.asarray(layer, np.int32).reshape(-1), (n,))
    # NaN compares false, so one test per column rejects non-finite values as well
    z_min = np.minimum(p0[:, 2], p1[:, 2])
    good = (radius > 0) & (radius < np.inf) & (w > 0) & (w < np.inf)
    good &= (np.abs(p0[:, 0]) < np.inf) & (np.abs(p0[:, 1]) < np.inf) & (p0[:, 2] < np.inf)
    good &= (np.abs(p1[:, 0]) < np.inf) & (np.abs(p1[:, 1]) < np.inf) & (p1[:, 2] < np.inf)
    in_front = good & (z_min >= near_m)
    crossing = good & ~in_front & (np.maximum(p0[:, 2], p1[:, 2]) >= near_m)
    m_front = int(np.count_nonzero(in_front))
    out = np.empty(m_front + int(np.count_nonzero(crossing)), SEGMENT_DTYPE)
    if m_front == n:  # the common case: every drop in front of the near plane
        out["start"], out["end"] = p0, p1
        out["radius"], out["weight"], out["layer"] = radius, w, lay
        out["v0"], out["v1"] = 0.0, 1.0
        return out
    head = out[:m_front]
    head["start"], head["end"] = p0[in_front], p1[in_front]
    head["radius"], head["weight"], head["layer"] = radius[in_front], w[in_front], lay[in_front]
    head["v0"], head["v1"] = 0.0, 1.0
    if m_front < out.shape[0]:
        start, end, t_lo, t_hi, _ = clip_segments(p0[crossing], p1[crossing], near_m)
        tail = out[m_front:]
        tail["start"], tail["end"] = start, end
        tail["radius"], tail["layer"] = radius[crossing], lay[crossing]
        tail["weight"] = w[crossing] * (t_hi - t_lo)
        tail["v0"], tail["v1"] = t_lo, t_hi
    return out


def pack_splats(
    positions_cam_m: np.ndarray,
    radius_m: np.ndarray,
    weight: np.ndarray,
    near_m: float = NEAR_PLANE_M,
) -> np.ndarray:
    """Sprite splats of sub-sampled droplets, each of weight w/S, as :data:`SPLAT_DTYPE`.

    NaN positions (droplet absent), positions in front of the near plane, and droplets
    with a radius or weight that is not positive and finite are dropped.

    Parameters
    ----------
    positions_cam_m : (S, N, 3) ndarray
    radius_m, weight : (N,) ndarray

    Returns
    -------
    (M,) ndarray of SPLAT_DTYPE
    """
    pos, radius, w, ok_droplet = _splat_inputs(positions_cam_m, radius_m, weight)
    ok = np.isfinite(pos).all(2) & (pos[..., 2] >= near_m) & ok_droplet[None, :]
    return _packed(pos, radius, w, np.flatnonzero(ok))  # sub-frame-major, as np.nonzero orders


def _splat_inputs(positions_cam_m, radius_m, weight):
    """(S, N, 3) positions, (N,) float64 radius and weight / S, and (N,) which droplets have a
    positive finite radius and weight (:func:`pack_splats`, :func:`split_splats`)."""
    pos = np.asarray(positions_cam_m)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"positions_cam_m must be (S, N, 3), got {pos.shape}")
    n_sub, n = pos.shape[:2]
    radius = np.broadcast_to(np.asarray(radius_m, np.float64).reshape(-1), (n,))
    w = np.broadcast_to(np.asarray(weight, np.float64).reshape(-1), (n,)) / n_sub
    return pos, radius, w, np.isfinite(radius) & (radius > 0) & np.isfinite(w) & (w > 0)


def _packed(pos: np.ndarray, radius: np.ndarray, w: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """SPLAT_DTYPE records of the (sub-frame, droplet) entries ``flat`` of (S, N, 3) ``pos``."""
    n = pos.shape[1]
    i = flat % n
    out = np.empty(flat.shape[0], SPLAT_DTYPE)
    out["centre"] = np.take(pos.reshape(-1, 3), flat, axis=0)
    out["radius"] = np.take(radius, i)
    out["weight"] = np.take(w, i)
    return out


def pack_sheets(vertices_cam_m: np.ndarray, radiance: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Triangle vertices with their triangle's premultiplied colour, as :data:`SHEET_DTYPE`.

    Parameters
    ----------
    vertices_cam_m : (K, 3, 3) ndarray
    radiance : (K, 3) ndarray
    alpha : (K,) ndarray

    Returns
    -------
    (3 K',) ndarray of SHEET_DTYPE
        Triangles with a non-finite value or a non-positive opacity are dropped.
    """
    v = np.asarray(vertices_cam_m, np.float64)
    rad = np.asarray(radiance, np.float64)
    a = np.asarray(alpha, np.float64).reshape(-1)
    ok = np.isfinite(v).all((1, 2)) & np.isfinite(rad).all(1) & np.isfinite(a) & (a > 0)
    v, rad, a = v[ok], rad[ok], a[ok]
    out = np.empty((v.shape[0], 3), SHEET_DTYPE)
    out["position"] = v
    out["colour"] = (rad * a[:, None])[:, None, :]
    out["alpha"] = a[:, None]
    return out.reshape(-1)


def split_splats(
    positions_cam_m: np.ndarray,
    radius_m: np.ndarray,
    weight: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    scene_z: np.ndarray,
    near_m: float = NEAR_PLANE_M,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The splats of :func:`pack_splats`, split by size: sprites, and point energies (level of detail).

    A splat whose projected disc is smaller than :data:`MIN_SPLAT_RADIUS_PX`
    (``max(fx, fy) r / z``) would be drawn by the sprite shader enlarged by ``s`` with weight
    ``w / s^2``: its quad of area ``4 rx ry s^2`` sampled at pixel centres adds about
    ``4 w rx ry`` times the sprite texture's mean (premultiplied RGBA). Such a splat becomes
    that energy at the pixel holding its projected centre, unless the scene depth there is
    in front of it (a fragment's test) or it is outside the image. The energy is exact (the
    sampled disc's only on average: it lights 0 to 4 pixel centres); the shape is lost, as
    pixel-centre sampling of a sub-pixel disc loses it anyway; the S sub-frame samples of a
    moving droplet still spread it along its path.

    The arithmetic is float64 on the radius and weight as :func:`pack_splats` stores them
    (float32), so the split and the energies are those of the packed splats. The sub-pixel
    splats are never packed: one pass over the (S, N) positions and one ``np.bincount``.

    Parameters
    ----------
    positions_cam_m : (S, N, 3) ndarray
    radius_m, weight : (N,) ndarray
        As for :func:`pack_splats` (weights are divided by S here).
    fx, fy, cx, cy : float
        Intrinsics [px].
    scene_z : (H, W) ndarray
        Scene planar depth with "no surface" as a huge value [m].
    near_m : float

    Returns
    -------
    sprites : (M,) ndarray of SPLAT_DTYPE
        The splats drawn as sprites, in :func:`pack_splats` order.
    energy : (H, W) float32 ndarray or None
        Point energy of each pixel (a layer gets ``energy * sprite_mean_rgba``); None when
        no splat is sub-pixel.
    """
    pos, radius, w, ok_droplet = _splat_inputs(positions_cam_m, radius_m, weight)
    r32 = radius.astype(np.float32).astype(np.float64)  # as packed
    w32 = w.astype(np.float32).astype(np.float64)
    x, y, z = (pos[..., c].astype(np.float64) for c in range(3))  # (S, N)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        valid = np.isfinite(x + y + z)  # NaN in any coordinate: the droplet is absent
        valid &= z >= near_m
        valid &= ok_droplet
        small = (max(fx, fy) * r32) / z < MIN_SPLAT_RADIUS_PX
        small &= valid
        sprites = _packed(pos, radius, w, np.flatnonzero(valid & ~small))
        if not small.any():
            return sprites, None
        h, wd = scene_z.shape
        energy = 4.0 * w32 * (fx * r32 / z) * (fy * r32 / z)
        # the pixel that holds the projected centre: [col, col + 1) x [row, row + 1)
        col = np.floor(fx * x / z + cx)
        row = np.floor(fy * y / z + cy)
    small &= (col >= 0) & (col < wd) & (row >= 0) & (row < h)
    flat = np.where(small, row * wd + col, 0).astype(np.intp)
    small &= z <= scene_z.reshape(-1)[flat]
    energy = np.where(small, energy, 0.0)
    emap = np.bincount(flat.reshape(-1), energy.reshape(-1), minlength=h * wd)
    return sprites, emap.astype(np.float32).reshape(h, wd)


def add_point_energies(energy: np.ndarray, sprite_mean_rgba: np.ndarray, out: np.ndarray) -> None:
    """``out += energy * sprite_mean_rgba`` at the pixels with energy (see :func:`split_splats`).

    Parameters
    ----------
    energy : (H, W) float32 ndarray
    sprite_mean_rgba : (4,) ndarray
        Mean of the premultiplied sprite texture.
    out : (H, W, 4) float32 ndarray
        Premultiplied layer, added to in place (only the lit pixels are touched).
    """
    flat = energy.reshape(-1)
    lit = np.flatnonzero(flat)
    rgba = out.reshape(-1, 4)
    rgba[lit] += flat[lit, None] * np.asarray(sprite_mean_rgba, np.float32)


def spread_scale(r_px_far: np.ndarray, length_px: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Factor s by which a segment's drawn radius grows (its weight shrinks by s^2).

    ``s = max(s0, s_spread)``: ``s0 = max(1, MIN_SPLAT_RADIUS_PX / r_px_far)`` the minimum
    size, and ``s_spread`` the least s with ``w f(s) <= max(MAX_SPREAD_ALPHA, f(s0))``, where
    ``f(s) = min(1, 2 s r / L) / s^2`` is the peak tau/T of the disc drawn at s (a pixel on the
    path is covered for 2 s r / L of the exposure, or all of it). The capsule shader computes
    the same (``capsule.vert``).

    Parameters
    ----------
    r_px_far : ndarray
        Projected radius at the segment's far end [px].
    length_px : ndarray
        Projected length of the segment [px].
    weight : ndarray
        Level-of-detail weight.

    Returns
    -------
    ndarray, float64, >= 1
    """
    r = np.asarray(r_px_far, np.float64)
    length = np.asarray(length_px, np.float64)
    w = np.asarray(weight, np.float64)
    s0 = np.maximum(1.0, MIN_SPLAT_RADIUS_PX / r)
    with np.errstate(divide="ignore", invalid="ignore"):
        streak = np.where(length > 1e-6, 2.0 * r / np.maximum(length, 1e-6), np.inf)
        f0 = np.minimum(1.0 / s0**2, streak / s0)
        target = np.maximum(MAX_SPREAD_ALPHA, f0)
        s_spread = np.minimum(np.sqrt(w / target), np.where(length > 1e-6, w * streak / target, np.inf))
    return np.maximum(s0, s_spread)


#: Most copies a thinned streak is drawn as (issue 15 §1, :func:`streak_copies`). On the sample
#: street at 640x360 and 25 mm/h the heaviest far drops (weight 1.5e4, peak alpha ~2.7 at the
#: minimum size) need 22 copies to reach MAX_SPREAD_ALPHA; 32 bounds the instances of a drop
#: (the pass's instances grow ~3x there: 11.8k drops, 35.8k copies). What a capped copy still
#: carries above MAX_SPREAD_ALPHA the capsule shader spreads, as before (slightly wider).
MAX_STREAK_COPIES: int = 32

#: Image area per copy of a thinned streak, in units of the copy's drawn footprint
#: ``(L + 2 r_d) x 2 r_d`` [1]: the copies of one drop are scattered uniformly over a disc of
#: ``m x`` this many footprints, so they rarely overlap (two copies' sum stays under the
#: clamp). An assumption that sets only where the copies fall, never their energy.
STREAK_COPY_AREA_FOOTPRINTS: float = 4.0


def streak_copies(data: np.ndarray, fx: float, fy: float, image_px=None) -> np.ndarray:
    """Thinned streaks drawn as several copies at their own positions (issue 15 §1).

    A far drop kept with weight w stands for w drops scattered through its slab. Drawn in one
    place at the minimum size its peak per-pixel alpha ``a = w f(s0)`` (:func:`spread_scale`)
    may be far above 1 (2.7 for the sample street's heaviest), and the capsule shader's
    widening alone (radius x sqrt(a / MAX_SPREAD_ALPHA)) turns it into a soft round disc up to
    ~15 px wide, which reads as a blob, not rain. So a segment the shader would widen (``a >
    max(MAX_SPREAD_ALPHA, f(s0))``, never one of weight 1) is
    drawn as ``m = min(MAX_STREAK_COPIES, ceil(a / max(MAX_SPREAD_ALPHA, f(s0))))`` copies of weight
    ``w / m``: the same streak (length, direction, depth, layer) translated in its own z-plane
    by an image offset uniform in a disc of area ``m STREAK_COPY_AREA_FOOTPRINTS`` footprints
    around it. The energy is the segment's exactly (m x w/m) before occlusion; each copy is
    depth-tested where it lands, which in expectation over the drops' uniform positions keeps
    the visible energy (a drop behind a wall moved beside it is as likely as the converse).
    Each copy is a thin streak of peak alpha ~MAX_SPREAD_ALPHA, so far rain reads as many
    faint short streaks, as the w drops would. Only segments not clipped at the near plane
    (``v0 = 0, v1 = 1``) are copied: a thinned far drop never reaches it.

    The offsets are a deterministic hash of the drop's radius (float32 bits, constant over a
    drop's life and continuous-random across drops) and the copy index, so a drop's copies keep
    their places from frame to frame and in every farm chunk.

    Parameters
    ----------
    data : (N,) ndarray of SEGMENT_DTYPE
        Packed segments (:func:`pack_segments`).
    fx, fy : float
        Focal lengths [px].
    image_px : (cx, cy, width, height), optional
        See :func:`streak_copy_plan`.

    Returns
    -------
    (M,) ndarray of SEGMENT_DTYPE
        ``data`` itself when no segment needs copies; else the segments that need none, then
        the copies.
    """
    if not data.shape[0]:
        return data
    whole = (data["v0"] == 0.0) & (data["v1"] == 1.0)
    src, shift, weight = streak_copy_plan(
        data["start"], data["end"], data["radius"], data["weight"], fx, fy, eligible=whole, image_px=image_px
    )
    if not src.size:
        return data
    copies = data[src]
    copies["start"] = data["start"][src] + shift
    copies["end"] = data["end"][src] + shift
    copies["weight"] = weight
    keep = np.ones(data.shape[0], bool)
    keep[src] = False
    return np.concatenate([data[keep], copies])


def streak_copy_plan(
    start_cam_m: np.ndarray,
    end_cam_m: np.ndarray,
    radius_m: np.ndarray,
    weight: np.ndarray,
    fx: float,
    fy: float,
    eligible: np.ndarray | None = None,
    image_px: tuple[float, float, float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The copies :func:`streak_copies` draws (also used by the numpy reference).

    Parameters
    ----------
    start_cam_m, end_cam_m : (N, 3) ndarray
        Segment ends [m], in front of the near plane.
    radius_m, weight : (N,) ndarray
        As packed (float32 values: the offsets hash the radius's bits).
    fx, fy : float
        Focal lengths [px].
    eligible : (N,) bool ndarray, optional
        Which segments may be copied (default all).
    image_px : (cx, cy, width, height), optional
        The image [px]: copies that would leave it are reflected into it.

    Returns
    -------
    src : (M,) intp
        The segment each copy is of (every copied segment appears m >= 2 times, consecutively).
    shift : (M, 3) float64
        Translation of the copy [m, camera frame; z = 0].
    weight : (M,) float64
        Weight of the copy, w / m.
    """
    p0 = np.asarray(start_cam_m, np.float64).reshape(-1, 3)
    p1 = np.asarray(end_cam_m, np.float64).reshape(-1, 3)
    r32 = np.ascontiguousarray(radius_m, np.float32).reshape(-1)
    w = np.asarray(weight, np.float64).reshape(-1)
    z_far = np.maximum(p0[:, 2], p1[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        r_px = min(fx, fy) * r32 / z_far
        length = np.hypot(
            fx * (p1[:, 0] / p1[:, 2] - p0[:, 0] / p0[:, 2]), fy * (p1[:, 1] / p1[:, 2] - p0[:, 1] / p0[:, 2])
        )
        s0 = np.maximum(1.0, MIN_SPLAT_RADIUS_PX / r_px)
        streak = np.where(length > 1e-6, 2.0 * r_px / np.maximum(length, 1e-6), np.inf)
        f0 = np.minimum(1.0 / s0**2, streak / s0)
        peak = w * f0
        # the spread rule's target (spread_scale): a drop of weight 1 is never copied
        target = np.maximum(MAX_SPREAD_ALPHA, f0)
    heavy = peak > target
    if eligible is not None:
        heavy &= eligible
    heavy = np.flatnonzero(heavy)
    counts = np.minimum(np.ceil(peak[heavy] / target[heavy]), MAX_STREAK_COPIES).astype(np.int64)
    src = np.repeat(heavy, counts)
    copy = np.arange(src.size) - np.repeat(np.cumsum(counts) - counts, counts)
    m = np.repeat(counts, counts).astype(np.float64)
    r_draw = s0[src] * r_px[src]
    footprint = (length[src] + 2.0 * r_draw) * 2.0 * r_draw
    radius_px = np.sqrt(m * STREAK_COPY_AREA_FOOTPRINTS * footprint / np.pi)
    with np.errstate(over="ignore"):
        key = r32[src].view(np.uint32).astype(np.uint64) * np.uint64(1_000_003) + copy.astype(np.uint64)
    u1 = _unit(key)
    u2 = _unit(key ^ np.uint64(0x94D049BB133111EB))
    rho = radius_px * np.sqrt(u1)
    dx = rho * np.cos(2.0 * np.pi * u2)
    dy = rho * np.sin(2.0 * np.pi * u2)
    if image_px is not None:
        # a copy that would leave the image is reflected into it (offset -> -offset on that
        # axis): the field's drops beyond the border, which are not drawn, would have sent
        # copies in as often (a uniform field), so the frame keeps its energy, not 2-3 % less
        cx, cy, width, height = image_px
        mid = 0.5 * (p0[src] + p1[src])
        x_mid = fx * mid[:, 0] / mid[:, 2] + cx
        y_mid = fy * mid[:, 1] / mid[:, 2] + cy
        dx = np.where((x_mid + dx < 0.0) | (x_mid + dx > width), -dx, dx)
        dy = np.where((y_mid + dy < 0.0) | (y_mid + dy > height), -dy, dy)
    z_mid = 0.5 * (p0[src, 2] + p1[src, 2])
    shift = np.zeros((src.size, 3))
    shift[:, 0] = dx * z_mid / fx
    shift[:, 1] = dy * z_mid / fy
    return src, shift, w[src] / m


def _unit(key: np.ndarray) -> np.ndarray:
    """Uniform [0, 1) doubles from uint64 keys (the splitmix64 finaliser's top 53 bits)."""
    with np.errstate(over="ignore"):
        z = key + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) / 9007199254740992.0
