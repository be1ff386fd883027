"""Filling the holes of a real depth map, occlusion-aware (issue 16).

Stereo and LiDAR depth has holes along every occlusion edge (the background strip one
view sees and the other does not; the LiDAR's shadow behind a foreground object), in
textureless or specular regions and at the border a stereo pair does not share. A hole
is *unknown* depth, not sky: it is filled from the surface around it, so that it
occludes the rain and takes the fog of that surface.

The rule, per hole pixel, along two lines through it (its row and its column):

1. On each line, find the nearest pixel with depth on either side (a sky pixel, or the
   image border, ends the search on that side: the sky is no surface to fill from).
2. If both ends exist and are one surface, interpolate linearly in *inverse* depth
   between them, which is exact on any plane (1/z is an affine function of the pixel
   coordinates there). They are one surface when the trend of 1/z at either end (from
   the next pixel with depth beyond it, up to :data:`SLOPE_BASE_MAX_PX` away and on the
   end's surface: sparse depth has gaps between its samples) predicts the other
   end within :data:`~compositor.scene.geometry.DEPTH_EDGE_RELATIVE_JUMP`, the relative
   jump the normals treat as an edge (a plain relative jump where an end has no such
   neighbour): a ground plane changes depth fast across a hole, an edge breaks the
   trend. If they are not (the line crosses a depth edge hidden in the hole), take the **farther** one:
   the hole lies on the background side of the edge, as the background-favouring
   interpolation of stereo post-processing assumes (an occlusion hole is background
   that the other view could not see, so the foreground must not grow into it).
3. With one end only (a strip at the image border), extend that end: along its 1/z
   trend for as many pixels as the trend was measured over (at most
   :data:`SLOPE_BASE_MAX_PX`), then unchanged: extrapolating the trend over a wide
   border strip would amplify the noise of real depth. A line whose other end is the
   sky is used only where no other line gives anything: that the surface ends at the sky
   says nothing about the hole (a band between a post's top and the sky is the wall
   behind it, not the post).
4. Of the two lines, use the one whose span across the hole is shorter (a one-sided
   span counts twice its length, and so does a line across an edge, from its farther
   end: only that end counts): the line that crosses the hole most narrowly is its most
   local estimate. At equal spans an interpolation wins over an extension, and
   that over a line crossing an edge (a one-pixel hole in the road below a wall is
   road), then the farther estimate.

A pixel whose row and column are both all holes up to the sky or the border is filled
in a second pass from the pixels filled in the first (repeated until none is left).
The reference is numpy, vectorised by running maxima of indices: O(H W) per pass; the render
uses the same rule compiled (:mod:`._hole_lines`, the same floats).
"""

from __future__ import annotations

import numpy as np

from ..scene.geometry import DEPTH_EDGE_RELATIVE_JUMP


def _line_estimate(
    z: np.ndarray, known: np.ndarray, stop: np.ndarray, edge_jump: float, r: np.ndarray, c: np.ndarray
):
    """Estimate and span along axis 1 (the rows) at the pixels ``(r, c)``.

    Parameters
    ----------
    z : (H, W) float64
        Depth, finite where ``known``.
    known : (H, W) bool
        Pixels to fill from.
    stop : (H, W) bool
        Pixels that end a search without giving a value (sky).
    edge_jump : float
    r, c : (N,) int
        The pixels to estimate (the holes left to fill).

    Returns
    -------
    estimate, span : (N,) float64
        NaN / inf where the line gives nothing.
    rank : (N,) int8
        0: two ends on one surface (interpolated), 1: one end (extended), 2: two ends
        on different surfaces (the farther one taken); the lower wins at equal spans.
    """
    h, w = z.shape
    index = np.arange(w, dtype=np.int32)[None, :]
    ends = known | stop
    # nearest end at or left / right of every pixel: running max / min of the ends' columns
    left_of = np.maximum.accumulate(np.where(ends, index, np.int32(-1)), axis=1)
    right_of = np.minimum.accumulate(np.where(ends, index, np.int32(w))[:, ::-1], axis=1)[:, ::-1]
    left, right = left_of[r, c], right_of[r, c]
    has_left = left >= 0
    has_right = right < w
    li = np.where(has_left, left, 0)
    ri = np.where(has_right, right, 0)
    has_left &= known[r, li]
    has_right &= known[r, ri]
    z_left = np.where(has_left, z[r, li], np.nan)
    z_right = np.where(has_right, z[r, ri], np.nan)
    d_left = (c - left).astype(np.float64)
    d_right = (right - c).astype(np.float64)

    n = len(r)
    estimate = np.full(n, np.nan)
    span = np.full(n, np.inf)
    both = has_left & has_right
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_left, inv_right = 1.0 / z_left, 1.0 / z_right
        # d(1/z)/d(col) at each end, from the next end beyond it (sparse depth: not adjacent)
        slope_left, base_left = _end_slope(
            z, known, r, li, left_of[r, np.maximum(li - 1, 0)], li >= 1, edge_jump
        )
        slope_right, base_right = _end_slope(
            z, known, r, ri, right_of[r, np.minimum(ri + 1, w - 1)], ri < w - 1, edge_jump
        )
        gap = (right - left).astype(np.float64)
        # one surface if either end's own trend reaches the other end (a zero trend where
        # the end has no neighbour on its surface: then the plain relative jump)
        smooth = _close(inv_left + slope_left * gap, inv_right, edge_jump) | _close(
            inv_right - slope_right * gap, inv_left, edge_jump
        )
        t = d_left / (d_left + d_right)
        inverse = (1.0 - t) * inv_left + t * inv_right
        # one end only: its trend, for no farther than the base that measured it
        ext_left = inv_left + slope_left * np.minimum(d_left, base_left)
        ext_right = inv_right - slope_right * np.minimum(d_right, base_right)
        ext_left = np.where(ext_left > 0, 1.0 / ext_left, z_left)
        ext_right = np.where(ext_right > 0, 1.0 / ext_right, z_right)
    left_farther = z_left >= z_right
    estimate[both] = np.where(smooth, 1.0 / inverse, np.where(left_farther, z_left, z_right))[both]
    rank = np.full(n, 1, np.int8)
    rank[both & smooth] = 0
    rank[both & ~smooth] = 2
    # across an edge only the farther end counts: as one-sided, from that end
    span[both] = np.where(smooth, d_left + d_right, 2.0 * np.where(left_farther, d_left, d_right))[both]
    # a line whose other end is the sky says only that the surface ends there: a last resort
    # (behind any line with an end on each side or at the image border)
    last_resort = 2.0 * (h + w)
    only_left = has_left & ~has_right
    estimate[only_left] = ext_left[only_left]
    span[only_left] = (2.0 * d_left + np.where(right < w, last_resort, 0.0))[only_left]
    only_right = has_right & ~has_left
    estimate[only_right] = ext_right[only_right]
    span[only_right] = (2.0 * d_right + np.where(left >= 0, last_resort, 0.0))[only_right]
    return estimate, span, rank


def _close(predicted_inverse: np.ndarray, inverse: np.ndarray, edge_jump: float) -> np.ndarray:
    """Two inverse depths within ``edge_jump`` of each other, relative (as depths are)."""
    return (predicted_inverse > 0) & (
        np.abs(predicted_inverse - inverse) <= edge_jump * np.fmin(predicted_inverse, inverse)
    )


#: Farthest [px] an end's outer neighbour may be for its 1/z trend (sparse depth has gaps).
SLOPE_BASE_MAX_PX = 8


def _end_slope(z, known, rows, end, outer, has_outer, edge_jump) -> tuple[np.ndarray, np.ndarray]:
    """d(1/z) per pixel along axis 1 from ``outer`` to ``end`` (column index arrays), and
    the distance between them [px]; both 0 where there is no outer pixel, it is unknown (sky) or farther than
    :data:`SLOPE_BASE_MAX_PX`, or across a depth edge from the end (a relative jump above
    ``edge_jump`` per pixel between them)."""
    w = z.shape[1]
    o = np.clip(outer, 0, w - 1)
    e = np.clip(end, 0, w - 1)
    k = np.abs(e - o).astype(np.float64)
    z_end, z_out = z[rows, e], z[rows, o]
    same = (
        has_outer
        & (outer >= 0)
        & (outer < w)
        & (k >= 1)
        & (k <= SLOPE_BASE_MAX_PX)
        & known[rows, o]
        & known[rows, e]
        & (np.abs(z_end - z_out) <= edge_jump * k * np.fmin(z_end, z_out))
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(same, (1.0 / z_end - 1.0 / z_out) / (e - o), 0.0), np.where(same, k, 0.0)


def _line_estimate_kernel(z, known, stop, edge_jump, todo, r, c):
    """:func:`_line_estimate` through the compiled pass of :mod:`._hole_lines` (the same
    floats), for the ``todo`` pixels ``(r, c)``."""
    from ._hole_lines import line_estimates  # numba: compiled or read from its cache

    estimate = np.empty(z.shape)
    span = np.empty(z.shape)
    rank = np.empty(z.shape, np.int8)
    line_estimates(
        np.ascontiguousarray(z, np.float64),
        np.ascontiguousarray(known),
        np.ascontiguousarray(stop),
        np.ascontiguousarray(todo),
        float(edge_jump),
        SLOPE_BASE_MAX_PX,
        estimate,
        span,
        rank,
    )
    return estimate[r, c], span[r, c], rank[r, c]


def fill_depth_holes(
    depth_m: np.ndarray,
    holes: np.ndarray,
    *,
    sky: np.ndarray | None = None,
    edge_jump: float = DEPTH_EDGE_RELATIVE_JUMP,
    backend: str = "kernel",
) -> np.ndarray:
    """Fill ``holes`` of a planar depth map from the surface around them (module rule).

    Parameters
    ----------
    depth_m : (H, W) float
        Planar depth [m]; finite and > 0 wherever it is neither a hole nor sky.
    holes : (H, W) bool
        Pixels to fill.
    sky : (H, W) bool, optional
        Pixels with no surface: never filled, never filled from, and they end the
        search for a neighbour.
    edge_jump : float
        Relative depth difference above which the two ends of a line are on different
        surfaces (then the farther one fills).
    backend : {"kernel", "numpy"}
        ``"kernel"``: the line estimates by one compiled walk per line (:mod:`._hole_lines`);
        ``"numpy"``: the vectorised reference, which the kernel matches bit for bit.

    Returns
    -------
    (H, W) float32
        ``depth_m`` with every hole filled; sky pixels keep their input value.

    Raises
    ------
    ValueError
        ``holes`` is not empty but no pixel has depth to fill from.
    """
    if backend not in ("kernel", "numpy"):
        raise ValueError(f"backend must be 'kernel' or 'numpy', got {backend!r}")
    z = np.array(depth_m, dtype=np.float64)
    holes = np.asarray(holes, bool)
    stop = np.zeros(z.shape, bool) if sky is None else np.asarray(sky, bool) & ~holes
    known = ~holes & ~stop
    if not holes.any():
        return z.astype(np.float32)
    if not known.any():
        raise ValueError("no pixel with depth to fill the holes from")
    todo = holes.copy()
    while todo.any():
        r, c = np.nonzero(todo)
        if backend == "kernel":
            est_h, span_h, rank_h = _line_estimate_kernel(z, known, stop, edge_jump, todo, r, c)
            est_v, span_v, rank_v = _line_estimate_kernel(z.T, known.T, stop.T, edge_jump, todo.T, c, r)
        else:
            est_h, span_h, rank_h = _line_estimate(z, known, stop, edge_jump, r, c)
            est_v, span_v, rank_v = _line_estimate(z.T, known.T, stop.T, edge_jump, c, r)
        tie = span_v == span_h
        farther_v = np.nan_to_num(est_v) > np.nan_to_num(est_h)
        use_v = (span_v < span_h) | (tie & (rank_v < rank_h)) | (tie & (rank_v == rank_h) & farther_v)
        estimate = np.where(use_v, est_v, est_h)
        ok = np.isfinite(estimate)
        if not ok.any():  # only when holes are sealed off from every surface by sky
            raise ValueError("holes enclosed by sky have no surface to fill from")
        z[r[ok], c[ok]] = estimate[ok]
        known[r[ok], c[ok]] = True
        todo[r[ok], c[ok]] = False
    return z.astype(np.float32)
