"""The line estimates of :mod:`compositor.io._holes` as one compiled pass per line (numba).

The numpy reference (``_holes._line_estimate``) finds each hole's nearest ends with running
maxima over the whole image and then gathers; at 1080p with a few per cent of holes that is
~0.3-0.7 s per depth frame, paid on every frame of a depth sequence. This kernel walks each
line once from both sides and evaluates the same expressions per hole pixel, in float64 and
in the same order, so it gives the reference's estimates, spans and ranks exactly (the tests
compare the filled depth bit for bit).
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit

_NAN = math.nan
_INF = math.inf


@njit
def _fmin(a, b):
    """numpy's fmin: the smaller, ignoring a NaN."""
    if math.isnan(a):
        return b
    if math.isnan(b):
        return a
    return a if a < b else b


@njit
def _close(predicted_inverse, inverse, edge_jump):
    """``_holes._close`` of two scalars."""
    return predicted_inverse > 0 and abs(predicted_inverse - inverse) <= edge_jump * _fmin(
        predicted_inverse, inverse
    )


@njit
def _end_slope(z_row, known_row, end, outer, has_outer, edge_jump, slope_max_px):
    """``_holes._end_slope`` at one end: (slope of 1/z per pixel, base [px]), both 0 if none."""
    w = z_row.size
    o = min(max(outer, 0), w - 1)
    e = min(max(end, 0), w - 1)
    k = np.float64(abs(e - o))
    z_end, z_out = z_row[e], z_row[o]
    same = (
        has_outer
        and outer >= 0
        and outer < w
        and k >= 1
        and k <= slope_max_px
        and known_row[o]
        and known_row[e]
        and abs(z_end - z_out) <= edge_jump * k * _fmin(z_end, z_out)
    )
    if not same:
        return 0.0, 0.0
    return (1.0 / z_end - 1.0 / z_out) / np.float64(e - o), k


@njit
def line_estimates(z, known, stop, todo, edge_jump, slope_max_px, estimate, span, rank):
    """For every ``todo`` pixel, its estimate, span and rank along its row
    (``_holes._line_estimate``); other pixels are left as they are.

    Parameters
    ----------
    z : (H, W) float64
    known, stop, todo : (H, W) bool
    edge_jump : float
    slope_max_px : int
        ``_holes.SLOPE_BASE_MAX_PX``.
    estimate, span : (H, W) float64
    rank : (H, W) int8
        Outputs.
    """
    h, w = z.shape
    left_of = np.empty(w, np.int64)
    right_of = np.empty(w, np.int64)
    last_resort = 2.0 * (h + w)
    for r in range(h):
        zr, kr, sr, tr = z[r], known[r], stop[r], todo[r]
        if not tr.any():
            continue
        last = -1
        for c in range(w):  # nearest end at or left of c
            if kr[c] or sr[c]:
                last = c
            left_of[c] = last
        last = w
        for c in range(w - 1, -1, -1):  # nearest end at or right of c
            if kr[c] or sr[c]:
                last = c
            right_of[c] = last
        for c in range(w):
            if not tr[c]:
                continue
            left, right = left_of[c], right_of[c]
            li = left if left >= 0 else 0
            ri = right if right < w else 0
            has_left = left >= 0 and kr[li]
            has_right = right < w and kr[ri]
            z_left = zr[li] if has_left else _NAN
            z_right = zr[ri] if has_right else _NAN
            d_left = np.float64(c - left)
            d_right = np.float64(right - c)
            inv_left = 1.0 / z_left
            inv_right = 1.0 / z_right
            slope_left, base_left = _end_slope(
                zr, kr, li, left_of[max(li - 1, 0)], li >= 1, edge_jump, slope_max_px
            )
            slope_right, base_right = _end_slope(
                zr, kr, ri, right_of[min(ri + 1, w - 1)], ri < w - 1, edge_jump, slope_max_px
            )
            if has_left and has_right:
                gap = np.float64(right - left)
                smooth = _close(inv_left + slope_left * gap, inv_right, edge_jump) or _close(
                    inv_right - slope_right * gap, inv_left, edge_jump
                )
                left_farther = z_left >= z_right
                if smooth:
                    t = d_left / (d_left + d_right)
                    inverse = (1.0 - t) * inv_left + t * inv_right
                    estimate[r, c] = 1.0 / inverse
                    span[r, c] = d_left + d_right
                    rank[r, c] = 0
                else:
                    estimate[r, c] = z_left if left_farther else z_right
                    span[r, c] = 2.0 * (d_left if left_farther else d_right)
                    rank[r, c] = 2
            elif has_left:
                ext = inv_left + slope_left * min(d_left, base_left)
                estimate[r, c] = 1.0 / ext if ext > 0 else z_left
                span[r, c] = 2.0 * d_left + (last_resort if right < w else 0.0)
                rank[r, c] = 1
            elif has_right:
                ext = inv_right - slope_right * min(d_right, base_right)
                estimate[r, c] = 1.0 / ext if ext > 0 else z_right
                span[r, c] = 2.0 * d_right + (last_resort if left >= 0 else 0.0)
                rank[r, c] = 1
            else:
                estimate[r, c] = _NAN
                span[r, c] = _INF
                rank[r, c] = 1
