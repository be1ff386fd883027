"""The capsule pass rasterised on the CPU: what ``shaders/capsule.*`` draws, as a numba kernel.

On software GL (Mesa's llvmpipe, the renderer of every machine without a GPU) the streak pass
is bound by its instances, not its pixels: llvmpipe sets up two triangles per capsule and
shades them in 4x4-pixel blocks, and a far streak is a quad about 1.6 px wide and 20 px long,
so most of each block it touches is wasted. On the 1080p sample street at 25 mm/h its ~57,000
capsules cover ~2.9 M pixel centres and cost llvmpipe ~0.25 s on both cores of the development
machine (~4 microseconds a capsule), a third of a frame's CPU time. Walked pixel row by pixel
row on the CPU, the same capsules take tens of milliseconds on one core, on the frame-prepare
threads, off the GL thread (``FrameRenderer.prepare``).

:func:`raster_segments` adds packed segments (:data:`~compositor.gl._prep.SEGMENT_DTYPE`, as
the instance buffer holds them) to an (H, W, 4) float32 layer exactly as the shaders do:
``capsule.vert``'s drawn radius (the minimum size and the spreading of weighted segments)
and quad, ``capsule.frag``'s exact time coverage, ``t*``, occlusion against the scene depth
at the pixel, the texture coordinates and the bilinear, clamp-to-edge fetch of the streak
texture array (see :mod:`compositor.gl.streaks` for the model). Which pixels it visits: every
pixel centre inside the quad grown by :data:`_QUAD_MARGIN_PX`, a superset of the centres GL
rasterises; the fragment test itself gives 0 coverage to any centre the disc never covers,
and the quad holds every centre it covers with 0.05 px to spare (``capsule.vert``), so the
set of pixels that receive energy is the shader's. The arithmetic is float64 (the shader's
float32 inputs promoted), accumulated in float32 as the RGBA32F target does: the GL result
and this one differ by float32 rounding and by the GL's bilinear weights
(``tests/gl/test_raster.py`` holds them together; the independent numpy reference is
:func:`compositor.gl.reference.streaks_numpy`).

GL stays the path on a GPU, where the capsules are cheap: :class:`~compositor.gl.renderer.Renderer`
picks by the GL renderer's name (``streak_raster="auto"``).
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit, stable_key_order
from ._prep import MAX_SPREAD_ALPHA, MIN_SPLAT_RADIUS_PX, SEGMENT_DTYPE, STATIC_MOTION_SQ

#: How far outside ``capsule.vert``'s quad the kernel still visits pixel centres [px]: a
#: superset, so that float rounding of the quad's corners never loses a centre GL shades
#: (the extra centres get no coverage from the fragment test).
_QUAD_MARGIN_PX = 0.02

#: Side of the image tiles the segments are drawn in the order of [px] (:func:`_tile_order`):
#: 32 rows of an RGBA32F layer 32 px wide are 16 KB, with the depth's 4 KB within L1/L2.
_ORDER_TILE_PX = 32

#: Pixel centres of a segment shaded at once (:func:`_shade`; more when the image is wider).
_SCRATCH = 4096

#: Words per packed segment (:data:`SEGMENT_DTYPE` is eleven 4-byte fields).
_WORDS = SEGMENT_DTYPE.itemsize // 4

#: ``capsule.vert``'s "no length" threshold [px] and its stand-in for infinity.
_MIN_LENGTH_PX = 1.0e-6
_BIG = 3.0e38


@njit
def _fetch(textures, layer, u_tex, v_tex, out3):
    """Bilinear, clamp-to-edge lookup of ``textures[layer]`` (rows, cols, 3) at normalised
    (u across = columns, v along = rows), texel centres at (i + 0.5) / size, as GL's
    ``texture()`` with LINEAR filtering and CLAMP_TO_EDGE; into ``out3``."""
    rows = textures.shape[1]
    cols = textures.shape[2]
    sx = u_tex * cols - 0.5
    sy = v_tex * rows - 0.5
    x0 = math.floor(sx)
    y0 = math.floor(sy)
    fx = sx - x0
    fy = sy - y0
    i0 = min(max(int(x0), 0), cols - 1)
    i1 = min(max(int(x0) + 1, 0), cols - 1)
    j0 = min(max(int(y0), 0), rows - 1)
    j1 = min(max(int(y0) + 1, 0), rows - 1)
    for ch in range(3):
        top = textures[layer, j0, i0, ch] * (1.0 - fx) + textures[layer, j0, i1, ch] * fx
        bottom = textures[layer, j1, i0, ch] * (1.0 - fx) + textures[layer, j1, i1, ch] * fx
        out3[ch] = top * (1.0 - fy) + bottom * fy


@njit
def _interval(x_lo, x_hi, lo, hi, base, inv_slope, sloped):
    """[x_lo, x_hi] cut to the x with ``lo <= base + x / inv_slope <= hi`` (a quad's pair of
    parallel edges across a pixel row); without slope (``sloped`` False) the whole row or,
    when ``base`` is outside [lo, hi], an empty interval."""
    if sloped:
        t1 = (lo - base) * inv_slope
        t2 = (hi - base) * inv_slope
        return max(x_lo, min(t1, t2)), min(x_hi, max(t1, t2))
    if lo <= base <= hi:
        return x_lo, x_hi
    return 1.0, 0.0


@njit
def _tile_order(words, fx, fy, cx, cy, height, width):
    """Segment indices sorted (stably, counting sort) by the :data:`_ORDER_TILE_PX` tile of
    their projected start, so that consecutive segments touch nearby rows of the layer and
    the depth (in the order given, a 1080p layer's 33 MB miss the caches on every row)."""
    n = words.shape[0]
    n_cols = width // _ORDER_TILE_PX + 1
    n_rows = height // _ORDER_TILE_PX + 1
    key = np.empty(n, np.int64)
    for i in range(n):
        z = words[i, 2]
        col = min(max(int((fx * words[i, 0] / z + cx) // _ORDER_TILE_PX), 0), n_cols - 1)
        row = min(max(int((fy * words[i, 1] / z + cy) // _ORDER_TILE_PX), 0), n_rows - 1)
        key[i] = row * n_cols + col
    return stable_key_order(key, n_rows * n_cols)


@njit
def _raster(words, layers, textures, scene_z, fx, fy, cx, cy, min_radius_px, max_spread_alpha, out):
    """Add every segment of ``words`` (M, 11) float32 / ``layers`` (M,) int32 to ``out``.

    Per segment, ``capsule.vert``'s arithmetic, then the pixel centres of its quad row by row
    into a scratch list, then :func:`_shade` over the list: a thin streak has one or two
    centres per row, so shading row by row left nothing for the vector units (measured on
    the 1080p street: 15 % of the kernel, the same floats)."""
    height, width = scene_z.shape
    f_min = min(fx, fy)
    f_max = max(fx, fy)
    inv_fx = 1.0 / fx
    inv_fy = 1.0 / fy
    radiance = np.empty(3)
    cap = max(_SCRATCH, width)  # a row's centres always fit
    pcol = np.empty(cap, np.int64)
    prow = np.empty(cap, np.int64)
    pcov = np.empty(cap)
    ptst = np.empty(cap)
    for i in _tile_order(words, fx, fy, cx, cy, height, width):
        sx0, sy0, sz0 = np.float64(words[i, 0]), np.float64(words[i, 1]), np.float64(words[i, 2])
        ex, ey, ez = np.float64(words[i, 3]), np.float64(words[i, 4]), np.float64(words[i, 5])
        radius = np.float64(words[i, 6])
        weight = np.float64(words[i, 7])
        tex_v0 = np.float64(words[i, 8])
        tex_v1 = np.float64(words[i, 9])
        layer = layers[i]
        # capsule.vert
        p0x = fx * sx0 / sz0 + cx
        p0y = fy * sy0 / sz0 + cy
        p1x = fx * ex / ez + cx
        p1y = fy * ey / ez + cy
        z_far = max(sz0, ez)
        z_near = min(sz0, ez)
        r_px_min = f_min * radius / z_far
        s = max(1.0, min_radius_px / r_px_min)
        dx = p1x - p0x
        dy = p1y - p0y
        length = math.sqrt(dx * dx + dy * dy)
        has_length = length > _MIN_LENGTH_PX
        streak = 2.0 * r_px_min / length if has_length else _BIG
        target = max(max_spread_alpha, min(1.0 / (s * s), streak / s))
        s_spread = min(math.sqrt(weight / target), weight * streak / target if has_length else _BIG)
        s = max(s, s_spread)
        r_draw = radius * s
        bound = f_max * r_draw / z_near + 0.05 + _QUAD_MARGIN_PX
        dir_x = dx / length if has_length else 1.0
        dir_y = dy / length if has_length else 0.0
        n_x = dir_y  # the image path's normal (s_y, -s_x)
        n_y = -dir_x
        b0x = ((ex - sx0) - (ez - sz0) * sx0 / sz0) / r_draw
        b0y = ((ey - sy0) - (ez - sz0) * sy0 / sz0) / r_draw
        z0 = sz0
        dz = ez - sz0
        inv_r = 1.0 / r_draw
        w_eff = weight / (s * s)
        # the quad: along in [-bound, length + bound], across in [-bound, bound] from p0
        a_lo, a_hi = -bound, length + bound
        c_lo, c_hi = -bound, bound
        ys = (
            p0y + dir_y * a_lo - n_y * c_lo,
            p0y + dir_y * a_lo - n_y * c_hi,
            p0y + dir_y * a_hi - n_y * c_lo,
            p0y + dir_y * a_hi - n_y * c_hi,
        )
        y_min = min(min(ys[0], ys[1]), min(ys[2], ys[3]))
        y_max = max(max(ys[0], ys[1]), max(ys[2], ys[3]))
        row_lo = max(0, int(math.ceil(y_min - 0.5)))
        row_hi = min(height - 1, int(math.floor(y_max - 0.5)))
        use_x = abs(dir_x) > 1.0e-12
        use_y = abs(dir_y) > 1.0e-12
        inv_dir_x = 1.0 / dir_x if use_x else 0.0
        inv_ndir_y = -1.0 / dir_y if use_y else 0.0
        n_vis = 0
        for row in range(row_lo, row_hi + 1):
            qy = row + 0.5
            ry = qy - p0y
            # the pixel centres (x, qy) of this row inside the quad: x - p0x in [x_lo, x_hi],
            # from along = (x - p0x) dir_x + ry dir_y in [a_lo, a_hi] and
            # across = -(x - p0x) dir_y + ry dir_x in [c_lo, c_hi]
            x_lo, x_hi = _interval(-1.0e30, 1.0e30, a_lo, a_hi, ry * dir_y, inv_dir_x, use_x)
            x_lo, x_hi = _interval(x_lo, x_hi, c_lo, c_hi, ry * dir_x, inv_ndir_y, use_y)
            if x_hi < x_lo:
                continue
            col_lo = max(0, int(math.ceil(p0x + x_lo - 0.5)))
            col_hi = min(width - 1, int(math.floor(p0x + x_hi - 0.5)))
            n_cols = col_hi - col_lo + 1
            if n_cols <= 0:
                continue
            if n_vis + n_cols > cap:
                _shade(n_vis, pcol, prow, pcov, ptst, p0x, p0y, b0x, b0y, z0, dz, inv_r, inv_fx, inv_fy,
                       n_x, n_y, tex_v0, tex_v1, w_eff, layer, textures, scene_z, radiance, out)  # fmt: skip
                n_vis = 0
            for col in range(col_lo, col_hi + 1):
                pcol[n_vis] = col
                prow[n_vis] = row
                n_vis += 1
        _shade(n_vis, pcol, prow, pcov, ptst, p0x, p0y, b0x, b0y, z0, dz, inv_r, inv_fx, inv_fy,
               n_x, n_y, tex_v0, tex_v1, w_eff, layer, textures, scene_z, radiance, out)  # fmt: skip


@njit
def _shade(n, pcol, prow, pcov, ptst, p0x, p0y, b0x, b0y, z0, dz, inv_r, inv_fx, inv_fy,
           n_x, n_y, tex_v0, tex_v1, w_eff, layer, textures, scene_z, radiance, out):  # fmt: skip
    """capsule.frag for the ``n`` pixel centres (pcol, prow) of one segment: the coverage
    and t* branch-free over all of them (vectorised), then the depth test, fetch and sum."""
    for j in range(n):
        ddx = (pcol[j] + 0.5 - p0x) * inv_fx
        ddy = (prow[j] + 0.5 - p0y) * inv_fy
        ax_ = -z0 * inv_r * ddx
        ay_ = -z0 * inv_r * ddy
        bx_ = b0x - dz * inv_r * ddx
        by_ = b0y - dz * inv_r * ddy
        a = bx_ * bx_ + by_ * by_
        b = ax_ * bx_ + ay_ * by_
        c = ax_ * ax_ + ay_ * ay_ - 1.0
        disc = b * b - a * c
        sq = math.sqrt(max(disc, 0.0))
        qq = -(b + sq) if b >= 0.0 else sq - b
        moving = a >= STATIC_MOTION_SQ
        inv_a = 1.0 / (a if moving else 1.0)
        r1 = qq * inv_a
        r2 = c / (qq if disc > 0.0 else 1.0)
        cover_m = min(max(r1, r2), 1.0) - max(min(r1, r2), 0.0)
        cover_m = cover_m if disc > 0.0 else 0.0
        cover_s = 1.0 if c <= 0.0 else 0.0
        pcov[j] = cover_m if moving else cover_s
        ptst[j] = min(max(-b * inv_a, 0.0), 1.0) if moving else 0.5
    for j in range(n):
        cover = pcov[j]
        if cover <= 0.0:
            continue
        tstar = ptst[j]
        row = prow[j]
        col = pcol[j]
        z = z0 + tstar * dz
        if z > scene_z[row, col]:
            continue
        qx = col + 0.5
        ry = row + 0.5 - p0y
        u = ((qx - p0x) * n_x + ry * n_y) * z * inv_r * inv_fx
        u = min(max(u, -1.0), 1.0)
        v = tex_v0 + (tex_v1 - tex_v0) * tstar
        _fetch(textures, layer, (u + 1.0) * 0.5, v, radiance)
        k = cover * w_eff
        out[row, col, 0] += np.float32(radiance[0] * k)
        out[row, col, 1] += np.float32(radiance[1] * k)
        out[row, col, 2] += np.float32(radiance[2] * k)
        out[row, col, 3] += np.float32(k)


def raster_segments(
    data: np.ndarray,
    textures: np.ndarray,
    scene_z: np.ndarray,
    intrinsics,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Add packed capsule segments to a premultiplied layer on the CPU, as the capsule
    shaders draw them into an additive RGBA32F target (see the module docstring).

    Parameters
    ----------
    data : (M,) ndarray of SEGMENT_DTYPE
        Segments as packed for the instance buffer (near-clipped,
        :func:`~compositor.gl._prep.pack_segments`; the streaks' copies and culling of
        :func:`~compositor.gl.streaks.split_streaks` already applied).
    textures : (L, h, w, 3) float32 ndarray
        The streak texture array (rows along the streak, columns across it); every segment's
        ``layer`` must index it.
    scene_z : (H, W) float32 ndarray
        The occlusion depth the GL passes draw against
        (:func:`~compositor.gl.targets.occlusion_depth`: "no surface" is 3e38).
    intrinsics : Intrinsics
    out : (H, W, 4) float32 ndarray, optional
        Added to in place (zeros when None).

    Returns
    -------
    (H, W, 4) float32 ndarray
        The unclamped additive sum (the renderer's alpha clamp comes after).
    """
    data = np.ascontiguousarray(data)
    if data.dtype != SEGMENT_DTYPE:
        raise ValueError(f"segments must be SEGMENT_DTYPE, got {data.dtype}")
    z = np.ascontiguousarray(scene_z, np.float32)
    if out is None:
        out = np.zeros((*z.shape, 4), np.float32)
    elif out.shape != (*z.shape, 4) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float32 {(*z.shape, 4)} array")
    tex = np.ascontiguousarray(textures, np.float32)
    words = data.view(np.float32).reshape(-1, _WORDS)
    layers = np.ascontiguousarray(data["layer"], np.int32)
    if layers.size and (layers.min() < 0 or layers.max() >= tex.shape[0]):
        raise ValueError(f"segment layer {layers.min()}..{layers.max()} outside 0..{tex.shape[0] - 1}")
    k = intrinsics
    _raster(
        words,
        layers,
        tex,
        z,
        float(k.fx),
        float(k.fy),
        float(k.cx),
        float(k.cy),
        float(MIN_SPLAT_RADIUS_PX),
        float(MAX_SPREAD_ALPHA),
        out,
    )
    return out
