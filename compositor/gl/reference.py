"""Numpy references of every render pass, pixel by pixel, in float64 (for tiny test scenes).

These follow the definitions in the docstrings of the passes (:mod:`compositor.gl.streaks`,
:mod:`~compositor.gl.droplets`, :mod:`~compositor.gl.sheets`, :mod:`~compositor.gl.composite`)
directly rather than the shaders' arithmetic: the coverage interval is solved on the unclipped
segment with the near plane as a constraint on t, the pixel ray is formed explicitly, and
the water-sheet pass intersects each pixel's ray with each triangle in 3D (instead of
rasterising projected, clipped triangles). They loop over instances and vectorise over
pixels, so they are meant for scenes of a few thousand pixels and a few hundred drops.

The analytic droplet mode shares one piece with the renderer: the time-slot-to-segment
rule :func:`compositor.gl._prep.droplet_segments` (a pure function of the sub-frame
positions); its agreement with the sprite average is tested separately.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..scene.camera import Intrinsics
from ._prep import (
    MIN_SPLAT_RADIUS_PX,
    NEAR_PLANE_M,
    STATIC_MOTION_SQ,
    droplet_segments,
    spread_scale,
    streak_copy_plan,
)
from .batches import DropletBatch, StreakBatch
from .droplets import premultiplied_sprite, sprite_mean_radiance


def pixel_centres(intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` pixel-centre coordinates, each (H, W) float64 (col + 0.5, row + 0.5)."""
    y, x = np.mgrid[0 : intrinsics.height, 0 : intrinsics.width].astype(np.float64)
    return x + 0.5, y + 0.5


def scene_depth_or_inf(depth_m: np.ndarray | None, intrinsics: Intrinsics) -> np.ndarray:
    """Scene depth with "no surface" (NaN, inf, <= 0, or no map at all) as +inf, (H, W)."""
    if depth_m is None:
        return np.full((intrinsics.height, intrinsics.width), np.inf)
    d = np.asarray(depth_m, np.float64)
    return np.where(np.isfinite(d) & (d > 0), d, np.inf)


def bilinear(image: np.ndarray, x_tex: np.ndarray, y_tex: np.ndarray) -> np.ndarray:
    """Bilinear lookup with clamp-to-edge, texel centres at integer + 0.5.

    Parameters
    ----------
    image : (h, w, C) ndarray
    x_tex, y_tex : ndarray, same shape
        Coordinates in texels (x along columns, y along rows).

    Returns
    -------
    (..., C) float64
    """
    h, w = image.shape[:2]
    sx = np.asarray(x_tex, np.float64) - 0.5
    sy = np.asarray(y_tex, np.float64) - 0.5
    x0 = np.floor(sx)
    y0 = np.floor(sy)
    fx = (sx - x0)[..., None]
    fy = (sy - y0)[..., None]
    i0 = np.clip(x0.astype(np.int64), 0, w - 1)
    i1 = np.clip(x0.astype(np.int64) + 1, 0, w - 1)
    j0 = np.clip(y0.astype(np.int64), 0, h - 1)
    j1 = np.clip(y0.astype(np.int64) + 1, 0, h - 1)
    img = np.asarray(image, np.float64)
    top = img[j0, i0] * (1 - fx) + img[j0, i1] * fx
    bottom = img[j1, i0] * (1 - fx) + img[j1, i1] * fx
    return top * (1 - fy) + bottom * fy


def clamp_alpha_numpy(layer: np.ndarray) -> np.ndarray:
    """Scale pixels with a > 1 by 1/a (rgb and a), the renderer's alpha clamp. (H, W, 4)."""
    out = np.array(layer, np.float64)
    a = out[..., 3:4]
    return np.where(a > 1.0, out / np.where(a > 1.0, a, 1.0), out)


def _segment_coverage(
    acc: np.ndarray,
    p0: np.ndarray,
    p1: np.ndarray,
    radius_m: float,
    weight: float,
    texture: np.ndarray,
    intrinsics: Intrinsics,
    scene_z: np.ndarray,
    near_m: float,
) -> None:
    """Add one moving disc's premultiplied contribution to ``acc`` (H, W, 4), in place."""
    k = intrinsics
    z0, z1 = float(p0[2]), float(p1[2])
    dz = z1 - z0
    # the exposure times with z(t) >= near
    if z0 >= near_m and z1 >= near_m:
        t_lo, t_hi = 0.0, 1.0
    elif z0 < near_m and z1 < near_m:
        return
    else:
        t_c = (near_m - z0) / dz
        t_lo, t_hi = (t_c, 1.0) if z0 < near_m else (0.0, t_c)
    z_lo, z_hi = max(z0 + t_lo * dz, near_m), max(z0 + t_hi * dz, near_m)
    # energy-preserving minimum size over the part of the exposure that is drawn
    r_px_min = min(k.fx, k.fy) * radius_m / max(z_lo, z_hi)
    # and the spreading of weighted segments (issue 15 §1), on the drawn (clipped) part
    seg_lo, seg_hi = p0 + t_lo * (p1 - p0), p0 + t_hi * (p1 - p0)
    seg_lo[2], seg_hi[2] = z_lo, z_hi
    length_px = float(np.hypot(*(k.project(seg_hi) - k.project(seg_lo))))
    scale = float(spread_scale(r_px_min, length_px, weight))
    r_draw = radius_m * scale
    w_eff = weight / scale**2

    x, y = pixel_centres(k)
    ray_x = (x - k.cx) / k.fx
    ray_y = (y - k.cy) / k.fy
    delta = p1 - p0
    # D(t) = P_xy(t) - z(t) ray = A + B t, in units of the drawn radius
    ax = (p0[0] - z0 * ray_x) / r_draw
    ay = (p0[1] - z0 * ray_y) / r_draw
    bx = (delta[0] - dz * ray_x) / r_draw
    by = (delta[1] - dz * ray_y) / r_draw
    a = bx * bx + by * by
    b = ax * bx + ay * by
    c = ax * ax + ay * ay - 1.0
    span = t_hi - t_lo
    static = a * span**2 < STATIC_MOTION_SQ
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        t1 = (-b - sq) / a
        t2 = (-b + sq) / a
        moving_cover = np.where(disc > 0, np.minimum(t2, t_hi) - np.maximum(t1, t_lo), 0.0)
        t_star_moving = np.clip(-b / a, t_lo, t_hi)
    t_mid = 0.5 * (t_lo + t_hi)
    c_mid = (ax + bx * t_mid) ** 2 + (ay + by * t_mid) ** 2 - 1.0
    cover = np.where(static, np.where(c_mid <= 0, span, 0.0), np.maximum(moving_cover, 0.0))
    t_star = np.where(static, t_mid, t_star_moving)
    hit = cover > 0
    if not np.any(hit):
        return
    cover, t_star = cover[hit], t_star[hit]
    p = p0[None, :] + t_star[:, None] * delta[None, :]
    visible = p[:, 2] <= scene_z[hit]
    # texture coordinates: v = exposure time, u = signed offset across the image direction
    c_px = k.project(p)
    r_px = k.fx * r_draw / p[:, 2]
    seg_lo = p0 + t_lo * delta
    seg_hi = p0 + t_hi * delta
    seg_lo[2], seg_hi[2] = z_lo, z_hi
    d_img = k.project(seg_hi) - k.project(seg_lo)
    length = float(np.hypot(*d_img))
    s = d_img / length if length > 1e-6 else np.array([1.0, 0.0])
    n = np.array([s[1], -s[0]])
    qx, qy = x[hit], y[hit]
    u = np.clip(((qx - c_px[:, 0]) * n[0] + (qy - c_px[:, 1]) * n[1]) / r_px, -1.0, 1.0)
    v = t_star
    rows, cols = texture.shape[:2]
    radiance = bilinear(texture, (u + 1.0) * 0.5 * cols, v * rows)
    kk = np.where(visible, cover * w_eff, 0.0)
    rr, cc = np.nonzero(hit)
    acc[rr, cc, :3] += radiance * kk[:, None]
    acc[rr, cc, 3] += kk


def streaks_numpy(
    batch: StreakBatch,
    intrinsics: Intrinsics,
    depth_m: np.ndarray | None,
    textures: np.ndarray,
    near_m: float = NEAR_PLANE_M,
) -> np.ndarray:
    """Reference of :meth:`Renderer.render_streaks`.

    Parameters
    ----------
    batch : StreakBatch
    intrinsics : Intrinsics
    depth_m : (H, W) ndarray or None
        Scene planar depth [m]; non-finite / <= 0 = no surface.
    textures : (L, h, w, 3) ndarray
    near_m : float

    Returns
    -------
    (H, W, 4) float64
        Premultiplied layer, alpha clamped.
    """
    scene_z = scene_depth_or_inf(depth_m, intrinsics)
    acc = np.zeros((intrinsics.height, intrinsics.width, 4))
    tex = np.asarray(textures, np.float64)
    # thinned streaks as copies (_prep.streak_copies): those entirely in front of the near plane
    start = np.asarray(batch.start_cam_m, np.float32).reshape(-1, 3)
    end = np.asarray(batch.end_cam_m, np.float32).reshape(-1, 3)
    radius = np.asarray(batch.radius_m, np.float32).reshape(-1)
    weight = np.asarray(batch.weight, np.float32).reshape(-1)
    with np.errstate(invalid="ignore"):
        whole = np.isfinite(start).all(1) & np.isfinite(end).all(1) & (radius > 0) & (weight > 0)
        whole &= (start[:, 2] >= near_m) & (end[:, 2] >= near_m)
    src, shift, w_copy = streak_copy_plan(
        start,
        end,
        radius,
        weight,
        intrinsics.fx,
        intrinsics.fy,
        eligible=whole,
        image_px=(intrinsics.cx, intrinsics.cy, intrinsics.width, intrinsics.height),
    )
    copied = np.zeros(len(batch), bool)
    copied[src] = True
    for i in range(len(batch)):
        p0 = np.asarray(batch.start_cam_m[i], np.float64)
        p1 = np.asarray(batch.end_cam_m[i], np.float64)
        r, w = float(batch.radius_m[i]), float(batch.weight[i])
        if copied[i] or not (np.isfinite(p0).all() and np.isfinite(p1).all() and r > 0 and w > 0):
            continue
        _segment_coverage(acc, p0, p1, r, w, tex[int(batch.layer[i])], intrinsics, scene_z, near_m)
    for j, i in enumerate(src):
        # the copy's ends as the renderer packs them (float32)
        p0 = (start[i] + shift[j]).astype(np.float32).astype(np.float64)
        p1 = (end[i] + shift[j]).astype(np.float32).astype(np.float64)
        w = float(np.float32(w_copy[j]))
        _segment_coverage(
            acc, p0, p1, float(radius[i]), w, tex[int(batch.layer[i])], intrinsics, scene_z, near_m
        )
    return clamp_alpha_numpy(acc)


def segments_numpy(
    start_cam_m: np.ndarray,
    end_cam_m: np.ndarray,
    radius_m: np.ndarray,
    weight: np.ndarray,
    intrinsics: Intrinsics,
    depth_m: np.ndarray | None,
    radiance_rgb: np.ndarray,
    near_m: float = NEAR_PLANE_M,
) -> np.ndarray:
    """Unclamped coverage of weighted segments of one constant radiance (the capsules of the
    analytic droplet mode), (H, W, 4) float64, premultiplied."""
    scene_z = scene_depth_or_inf(depth_m, intrinsics)
    acc = np.zeros((intrinsics.height, intrinsics.width, 4))
    tex = np.asarray(radiance_rgb, np.float64).reshape(1, 1, 3)
    for i in range(np.shape(radius_m)[0]):
        r, w = float(radius_m[i]), float(weight[i])
        if r > 0 and w > 0:
            p0, p1 = np.asarray(start_cam_m[i], np.float64), np.asarray(end_cam_m[i], np.float64)
            _segment_coverage(acc, p0, p1, r, w, tex, intrinsics, scene_z, near_m)
    return acc


def droplets_numpy(
    batch: DropletBatch,
    intrinsics: Intrinsics,
    depth_m: np.ndarray | None,
    sprite: np.ndarray,
    mode: str = "subframes",
    near_m: float = NEAR_PLANE_M,
) -> np.ndarray:
    """Reference of :meth:`Renderer.render_droplets`.

    Parameters
    ----------
    batch : DropletBatch
    intrinsics : Intrinsics
    depth_m : (H, W) ndarray or None
    sprite : (s, s, 4) ndarray
        Straight RGB radiance + disc coverage A.
    mode : {"subframes", "analytic"}
    near_m : float

    Returns
    -------
    (H, W, 4) float64
        Premultiplied layer, alpha clamped.
    """
    k = intrinsics
    scene_z = scene_depth_or_inf(depth_m, k)
    acc = np.zeros((k.height, k.width, 4))
    pos = np.asarray(batch.positions_cam_m, np.float64)
    if mode == "analytic":
        start, end, radius, weight = droplet_segments(pos, batch.radius_m, batch.weight)
        mean = sprite_mean_radiance(sprite).reshape(1, 1, 3)
        for i in range(start.shape[0]):
            if radius[i] > 0 and weight[i] > 0:
                _segment_coverage(
                    acc, start[i], end[i], float(radius[i]), float(weight[i]), mean, k, scene_z, near_m
                )
        return clamp_alpha_numpy(acc)
    if mode != "subframes":
        raise ValueError(f"unknown droplet mode {mode!r}")
    premult = premultiplied_sprite(sprite)
    size = premult.shape[0]
    x, y = pixel_centres(k)
    n_sub = pos.shape[0]
    for s in range(n_sub):
        for i in range(pos.shape[1]):
            p = pos[s, i]
            r, w = float(batch.radius_m[i]), float(batch.weight[i]) / n_sub
            if not np.isfinite(p).all() or p[2] < near_m or not (r > 0 and w > 0):
                continue
            c = k.project(p)
            rx, ry = k.fx * r / p[2], k.fy * r / p[2]
            scale = max(1.0, MIN_SPLAT_RADIUS_PX / min(rx, ry))
            ox = (x - c[0]) / (rx * scale)
            oy = (y - c[1]) / (ry * scale)
            inside = (np.abs(ox) <= 1) & (np.abs(oy) <= 1) & (p[2] <= scene_z)
            if not np.any(inside):
                continue
            sample = bilinear(premult, (ox[inside] + 1) * 0.5 * size, (oy[inside] + 1) * 0.5 * size)
            acc[inside] += sample * (w / scale**2)
    return clamp_alpha_numpy(acc)


def triangles_numpy(
    vertices_cam_m: np.ndarray,
    radiance: np.ndarray,
    alpha: np.ndarray,
    intrinsics: Intrinsics,
    depth_m: np.ndarray | None,
    near_m: float = NEAR_PLANE_M,
) -> np.ndarray:
    """Reference of :meth:`Renderer.render_triangles`: pixel rays intersected with triangles.

    Returns
    -------
    (H, W, 4) float64
        The raw additive premultiplied sum (no alpha clamp).
    """
    k = intrinsics
    scene_z = scene_depth_or_inf(depth_m, k)
    x, y = pixel_centres(k)
    ray = np.stack([(x - k.cx) / k.fx, (y - k.cy) / k.fy, np.ones_like(x)], axis=-1)
    acc = np.zeros((k.height, k.width, 4))
    verts = np.asarray(vertices_cam_m, np.float64)
    for tri, rad, a in zip(
        verts, np.asarray(radiance, np.float64), np.asarray(alpha, np.float64), strict=True
    ):
        if not (np.isfinite(tri).all() and np.isfinite(rad).all() and a > 0):
            continue
        # Moller-Trumbore from the camera centre; the ray parameter is the planar z (ray.z = 1)
        e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
        pv = np.cross(ray, e2)
        det = pv @ e1
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = -tri[0]
            bu = (pv @ tv) * inv
            qv = np.cross(tv, e1)
            bv = (ray * qv).sum(-1) * inv
            z = (qv @ e2) * inv
        hit = (np.abs(det) > 1e-15) & (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (z >= near_m)
        hit &= z <= scene_z
        acc[hit, :3] += a * rad
        acc[hit, 3] += a
    return acc


def over_numpy(background: np.ndarray, layers: Sequence[np.ndarray]) -> np.ndarray:
    """Premultiplied over: layers[0] over layers[1] over ... over background.

    Each layer is alpha-clamped first (:func:`clamp_alpha_numpy`), as the renderer does.

    Parameters
    ----------
    background : (H, W, 3) ndarray
    layers : sequence of (H, W, 4) ndarray

    Returns
    -------
    (H, W, 3) float64
    """
    out = np.asarray(background, np.float64).copy()
    for layer in reversed(list(layers)):
        lay = clamp_alpha_numpy(layer)
        out = lay[..., :3] + (1.0 - lay[..., 3:4]) * out
    return out


def composite_encoded_numpy(
    background_codes: np.ndarray, layers: Sequence[np.ndarray], transfer: str = "srgb"
) -> np.ndarray:
    """Reference of :meth:`Renderer.composite_encoded`: decode, over, encode (uint8 / uint16)."""
    from ..io._transfer import decode_integers, encode_integers

    codes = np.asarray(background_codes)
    linear = decode_integers(codes, transfer).astype(np.float64)
    return encode_integers(over_numpy(linear, layers).astype(np.float32), transfer, codes.dtype.type)
