"""Filling the holes of a real depth map, occlusion-aware (issue 16).

Stereo and LiDAR depth has holes along every occlusion edge (the background strip one
view sees and the other does not; the LiDAR's shadow behind a foreground object), in
textureless or specular regions and at the border a stereo pair does not share. A hole
is *unknown* depth, not sky: it is filled from the surface around it, so that it
occludes the rain and takes the fog of that surface.

The rule, per hole pixel, along two lines through it (its row and its column):

1. On each line, find the nearest pixel with depth on either side (a sky pixel, or the
   image border, ends the search on that side: the sky is no surface to fill from).
2. If both ends exist and their depths are one surface (relative difference at most
   :data:`~compositor.scene.geometry.DEPTH_EDGE_RELATIVE_JUMP`, the same test the
   normals use), interpolate linearly in *inverse* depth between them, which is exact on
   any plane (1/z is an affine function of the pixel coordinates there). If they are
   not (the line crosses a depth edge hidden in the hole), take the **farther** one:
   the hole lies on the background side of the edge, as the background-favouring
   interpolation of stereo post-processing assumes (an occlusion hole is background
   that the other view could not see, so the foreground must not grow into it).
3. With one end only (a strip at the image border, a hole against the sky), extend
   that end's depth.
4. Of the two lines, use the one whose span across the hole is shorter (a one-sided
   span counts twice its length): the line that crosses the hole most narrowly is its
   most local estimate. At equal spans the farther estimate wins.

A pixel whose row and column are both all holes up to the sky or the border is filled
in a second pass from the pixels filled in the first (repeated until none is left).
Pure numpy, vectorised by running maxima of indices: O(H W) per pass.
"""

from __future__ import annotations

import numpy as np

from ..scene.geometry import DEPTH_EDGE_RELATIVE_JUMP


def _line_estimate(z: np.ndarray, known: np.ndarray, stop: np.ndarray, edge_jump: float):
    """Estimate and span along axis 1 (rows) for every pixel.

    Parameters
    ----------
    z : (H, W) float64
        Depth, finite where ``known``.
    known : (H, W) bool
        Pixels to fill from.
    stop : (H, W) bool
        Pixels that end a search without giving a value (sky).
    edge_jump : float

    Returns
    -------
    estimate, span : (H, W) float64
        NaN / inf where the line gives nothing.
    """
    h, w = z.shape
    cols = np.broadcast_to(np.arange(w, dtype=np.int32), (h, w))
    ends = known | stop
    left = np.maximum.accumulate(np.where(ends, cols, np.int32(-1)), axis=1)
    right = np.minimum.accumulate(np.where(ends, cols, np.int32(w))[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    has_left = left >= 0
    has_right = right < w
    li = np.where(has_left, left, 0)
    ri = np.where(has_right, right, 0)
    has_left &= known[rows, li]
    has_right &= known[rows, ri]
    z_left = np.where(has_left, z[rows, li], np.nan)
    z_right = np.where(has_right, z[rows, ri], np.nan)
    d_left = (cols - left).astype(np.float64)
    d_right = (right - cols).astype(np.float64)

    estimate = np.full((h, w), np.nan)
    span = np.full((h, w), np.inf)
    both = has_left & has_right
    with np.errstate(invalid="ignore", divide="ignore"):
        t = d_left / (d_left + d_right)
        inverse = (1.0 - t) / z_left + t / z_right
        smooth = np.abs(z_left - z_right) <= edge_jump * np.fmin(z_left, z_right)
    estimate[both] = np.where(smooth, 1.0 / inverse, np.fmax(z_left, z_right))[both]
    span[both] = (d_left + d_right)[both]
    only_left = has_left & ~has_right
    estimate[only_left] = z_left[only_left]
    span[only_left] = 2.0 * d_left[only_left]
    only_right = has_right & ~has_left
    estimate[only_right] = z_right[only_right]
    span[only_right] = 2.0 * d_right[only_right]
    return estimate, span


def fill_depth_holes(
    depth_m: np.ndarray,
    holes: np.ndarray,
    *,
    sky: np.ndarray | None = None,
    edge_jump: float = DEPTH_EDGE_RELATIVE_JUMP,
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

    Returns
    -------
    (H, W) float32
        ``depth_m`` with every hole filled; sky pixels keep their input value.

    Raises
    ------
    ValueError
        ``holes`` is not empty but no pixel has depth to fill from.
    """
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
        est_h, span_h = _line_estimate(z, known, stop, edge_jump)
        est_v, span_v = _line_estimate(z.T, known.T, stop.T, edge_jump)
        est_v, span_v = est_v.T, span_v.T
        use_v = (span_v < span_h) | ((span_v == span_h) & (np.nan_to_num(est_v) > np.nan_to_num(est_h)))
        estimate = np.where(use_v, est_v, est_h)
        filled = todo & np.isfinite(estimate)
        if not filled.any():  # only when holes are sealed off from every surface by sky
            raise ValueError("holes enclosed by sky have no surface to fill from")
        z[filled] = estimate[filled]
        known |= filled
        todo &= ~filled
    return z.astype(np.float32)
