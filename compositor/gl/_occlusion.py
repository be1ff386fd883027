"""Conservative occlusion culling of capsule instances on the CPU, before they reach GL.

The capsule shader discards a fragment whose drop is behind the scene at that pixel
(``occluded(z)`` in ``shaders/fragment.glsl``: ``z(t*) > scene_z``, with ``z(t*)`` the drop's
depth at the time it is closest to the pixel ray, between its two ends). A segment whose
nearer end is behind the scene everywhere its quad can cover therefore adds nothing, but
software GL still sets up its two triangles and shades its fragments: on the sample street at
1080p, 25 mm/h, 66 % of the streak instances (37 % of the fragments) are such drops, behind
the road and the walls (the drop field fills the frustum beyond them).

:func:`cull_hidden_segments` drops exactly those: a segment is culled when
``min(z0, z1) > (1 + 1e-6) max(scene_z over its quad's tiles)``, the maximum taken over
:data:`OCCLUSION_TILE_PX`-square tiles (:func:`depth_tile_maxima`) that hold every pixel the
quad can touch: its ends' bounding box grown by ``sqrt(2) b + 1`` px, ``b`` an upper bound of
the quad's half-width (``capsule.vert``'s, with the shader's widening bounded by
``max(s0, sqrt(w / MAX_SPREAD_ALPHA))``; the extra pixel and the 1e-6 cover float32 rounding
and vertex snapping). A
segment whose quad lies wholly outside the image is culled too (no fragment is generated
there). Every culled segment would have been discarded fragment by fragment, so the image
is the same to the bit (additions of nothing); the renderer tests compare it with and without
culling.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit
from ._prep import MAX_SPREAD_ALPHA, MIN_SPLAT_RADIUS_PX

#: Side of the square tiles over which the scene depth's maxima are taken [px]. Smaller tiles
#: cull more at the edges of walls, larger ones cost less to look up; 16 px culls 66 % of the
#: sample street's streaks at 1080p (8 px: 67 %).
OCCLUSION_TILE_PX: int = 16

#: Relative margin of the depth test (float32 rounding of the shader's ``z(t*)``).
_DEPTH_MARGIN = 1.0e-6


def depth_tile_maxima(scene_z: np.ndarray, tile_px: int = OCCLUSION_TILE_PX) -> np.ndarray:
    """(ceil(H / t), ceil(W / t)) float32: the largest scene depth of each t x t tile (the
    tiles at the right and bottom edges hold what is left of the image)."""
    z = np.asarray(scene_z, np.float32)
    h, w = z.shape
    th, tw = -(-h // tile_px), -(-w // tile_px)
    padded = np.full((th * tile_px, tw * tile_px), -np.inf, np.float32)
    padded[:h, :w] = z
    return padded.reshape(th, tile_px, tw, tile_px).max(axis=(1, 3))


@njit
def _visible(start, end, radius, weight, fx, fy, cx, cy, width, height, tiles, tile_px, margin):
    """keep[i]: segment i may put a fragment in front of the scene (see the module docstring)."""
    n = start.shape[0]
    th, tw = tiles.shape
    f_min = min(fx, fy)
    f_max = max(fx, fy)
    keep = np.ones(n, np.bool_)
    for i in range(n):
        z0 = float(start[i, 2])
        z1 = float(end[i, 2])
        z_near = min(z0, z1)
        r = float(radius[i])
        w = float(weight[i])
        if not (z_near > 0.0 and z_near < np.inf and r > 0.0 and r < np.inf and w > 0.0 and w < np.inf):
            continue
        x0 = fx * start[i, 0] / z0 + cx
        y0 = fy * start[i, 1] / z0 + cy
        x1 = fx * end[i, 0] / z1 + cx
        y1 = fy * end[i, 1] / z1 + cy
        if not (math.isfinite(x0) and math.isfinite(y0) and math.isfinite(x1) and math.isfinite(y1)):
            continue
        # the quad's half-width b = max(fx, fy) r s / z_near + 0.05 (capsule.vert), with the
        # shader's widening s = max(s0, s_spread) bounded above by max(s0, sqrt(w / MAX_SPREAD_ALPHA))
        # (s_spread <= sqrt(w / target), target >= MAX_SPREAD_ALPHA): a reach at least the quad's
        s0 = max(1.0, MIN_SPLAT_RADIUS_PX * max(z0, z1) / (f_min * r))
        s = max(s0, math.sqrt(w / MAX_SPREAD_ALPHA))
        reach = math.sqrt(2.0) * (f_max * r * s / z_near + 0.05) + 1.0
        lo_x = min(x0, x1) - reach
        hi_x = max(x0, x1) + reach
        lo_y = min(y0, y1) - reach
        hi_y = max(y0, y1) + reach
        if hi_x < 0.0 or hi_y < 0.0 or lo_x > width or lo_y > height:
            keep[i] = False
            continue
        c0 = max(0, int(lo_x // tile_px))
        c1 = min(tw - 1, int(hi_x // tile_px))
        r0 = max(0, int(lo_y // tile_px))
        r1 = min(th - 1, int(hi_y // tile_px))
        deepest = -np.inf
        for row in range(r0, r1 + 1):
            for col in range(c0, c1 + 1):
                deepest = max(deepest, tiles[row, col])
        if z_near > deepest * (1.0 + margin):
            keep[i] = False
    return keep


def cull_hidden_segments(
    data: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    tile_maxima: np.ndarray,
    tile_px: int = OCCLUSION_TILE_PX,
) -> np.ndarray:
    """The packed segments (``SEGMENT_DTYPE``) that can show in front of the scene.

    Parameters
    ----------
    data : (N,) ndarray of SEGMENT_DTYPE
        Packed segments, as the capsule shader draws them (after any copies).
    fx, fy, cx, cy : float
        Intrinsics [px].
    width, height : int
        Image size [px].
    tile_maxima : (ceil(H / t), ceil(W / t)) float32 ndarray
        :func:`depth_tile_maxima` of the occlusion depth the pass draws against.
    tile_px : int

    Returns
    -------
    (M,) ndarray of SEGMENT_DTYPE
        ``data`` without the segments hidden behind the scene everywhere (order kept).
    """
    if not data.shape[0]:
        return data
    keep = _visible(data["start"], data["end"], data["radius"], data["weight"], float(fx), float(fy),
                    float(cx), float(cy), float(width), float(height),
                    np.ascontiguousarray(tile_maxima, np.float32), int(tile_px), _DEPTH_MARGIN)  # fmt: skip
    return data if keep.all() else data[keep]
