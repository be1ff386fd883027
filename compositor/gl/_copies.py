"""Thinned streaks drawn as copies, as one numba pass (issue 17).

:func:`streak_copies` is :func:`compositor.gl._prep.streak_copies` (the rule, its numpy
implementation and its reference: see there) in one compiled pass over the packed segments:
the plan (which segments are copied, how many times, where each copy goes) and the output
(the segments not copied, then the copies) written straight into a new SEGMENT_DTYPE array.
numpy's version spends most of its time gathering and scattering the structured array's
fields (~45 ms a frame on the 1080p street, ~250k drops, on the streak thread); this one a
few milliseconds.

The arithmetic is the numpy version's, operation for operation in float64; the sines and
cosines of the copies' offsets are libm's here and numpy's there, which may differ in the last
bit, so a copy's position may differ by a float32 rounding (``tests/gl/test_streak_copies.py``
compares the two).
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit
from ._prep import (
    MAX_SPREAD_ALPHA,
    MAX_STREAK_COPIES,
    MIN_SPLAT_RADIUS_PX,
    SEGMENT_DTYPE,
    STREAK_COPY_AREA_FOOTPRINTS,
)

_WORDS = SEGMENT_DTYPE.itemsize // 4
_KEY_MULT = np.uint64(1_000_003)
_KEY_XOR = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO53 = 9007199254740992.0


@njit
def _unit(key):
    """``_prep._unit`` of one uint64 key: the splitmix64 finaliser's top 53 bits in [0, 1)."""
    z = key + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return np.float64(z >> _S11) / _TWO53


@njit
def _r_px(f_min, r32, z_far):
    """``min(fx, fy) * r32 / z_far`` as numpy computes it for a float32 radius array: the
    product in float32 (a Python float is cast to the array's dtype, NEP 50), the quotient by
    the float64 depth in float64."""
    return np.float64(np.float32(f_min) * r32) / z_far


@njit
def _copy_counts(f32, fx, fy, min_radius_px, max_spread_alpha, max_copies):
    """(N,) int64: copies of each segment (0: drawn as it is); ``_prep.streak_copy_plan``'s
    ``heavy`` and ``counts``, for the segments with v0 = 0 and v1 = 1."""
    n = f32.shape[0]
    counts = np.zeros(n, np.int64)
    f_min = min(fx, fy)
    for i in range(n):
        if not (f32[i, 8] == 0.0 and f32[i, 9] == 1.0):
            continue
        x0, y0, z0 = np.float64(f32[i, 0]), np.float64(f32[i, 1]), np.float64(f32[i, 2])
        x1, y1, z1 = np.float64(f32[i, 3]), np.float64(f32[i, 4]), np.float64(f32[i, 5])
        r_px = _r_px(f_min, f32[i, 6], max(z0, z1))
        length = math.hypot(fx * (x1 / z1 - x0 / z0), fy * (y1 / z1 - y0 / z0))
        s0 = max(1.0, min_radius_px / r_px)
        streak = 2.0 * r_px / max(length, 1e-6) if length > 1e-6 else np.inf
        f0 = min(1.0 / s0**2, streak / s0)
        peak = np.float64(f32[i, 7]) * f0
        target = max(max_spread_alpha, f0)
        if peak > target:
            counts[i] = min(math.ceil(peak / target), max_copies)
    return counts


@njit
def _write(words, f32, counts, fx, fy, cx, cy, width, height, reflect, min_radius_px, area_footprints, out,
           out_f32):  # fmt: skip
    """The segments without copies, then every copy (``_prep.streak_copies``'s order)."""
    n = words.shape[0]
    f_min = min(fx, fy)
    k = 0
    for i in range(n):
        if counts[i] == 0:
            for c in range(words.shape[1]):
                out[k, c] = words[i, c]
            k += 1
    for i in range(n):
        m = counts[i]
        if m == 0:
            continue
        x0, y0, z0 = np.float64(f32[i, 0]), np.float64(f32[i, 1]), np.float64(f32[i, 2])
        x1, y1, z1 = np.float64(f32[i, 3]), np.float64(f32[i, 4]), np.float64(f32[i, 5])
        r32 = f32[i, 6]
        r_px = _r_px(f_min, r32, max(z0, z1))
        length = math.hypot(fx * (x1 / z1 - x0 / z0), fy * (y1 / z1 - y0 / z0))
        s0 = max(1.0, min_radius_px / r_px)
        r_draw = s0 * r_px
        footprint = (length + 2.0 * r_draw) * 2.0 * r_draw
        radius_px = math.sqrt(np.float64(m) * area_footprints * footprint / math.pi)
        xm, ym, zm = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)
        x_mid = fx * xm / zm + cx
        y_mid = fy * ym / zm + cy
        bits = np.uint64(words[i, 6])
        w_copy = np.float32(np.float64(f32[i, 7]) / np.float64(m))
        for j in range(m):
            key = bits * _KEY_MULT + np.uint64(j)
            u1 = _unit(key)
            u2 = _unit(key ^ _KEY_XOR)
            rho = radius_px * math.sqrt(u1)
            dx = rho * math.cos(2.0 * math.pi * u2)
            dy = rho * math.sin(2.0 * math.pi * u2)
            if reflect:
                if x_mid + dx < 0.0 or x_mid + dx > width:
                    dx = -dx
                if y_mid + dy < 0.0 or y_mid + dy > height:
                    dy = -dy
            sx = dx * zm / fx
            sy = dy * zm / fy
            for c in range(words.shape[1]):  # the segment as it is (depths, radius, v, layer) ...
                out[k, c] = words[i, c]
            out_f32[k, 0] = np.float32(x0 + sx)
            out_f32[k, 1] = np.float32(y0 + sy)
            out_f32[k, 3] = np.float32(x1 + sx)
            out_f32[k, 4] = np.float32(y1 + sy)
            out_f32[k, 7] = w_copy  # ... moved in its z-plane, with its share of the weight
            k += 1


def streak_copies(data: np.ndarray, fx: float, fy: float, image_px=None) -> np.ndarray:
    """:func:`compositor.gl._prep.streak_copies` as one compiled pass (see the module
    docstring): the same parameters, and the same (M,) SEGMENT_DTYPE result (``data`` itself
    when no segment needs copies)."""
    if not data.shape[0]:
        return data
    data = np.ascontiguousarray(data)
    if data.dtype != SEGMENT_DTYPE:
        raise ValueError(f"segments must be SEGMENT_DTYPE, got {data.dtype}")
    words = data.view(np.uint32).reshape(-1, _WORDS)
    f32 = data.view(np.float32).reshape(-1, _WORDS)
    counts = _copy_counts(f32, float(fx), float(fy), MIN_SPLAT_RADIUS_PX, MAX_SPREAD_ALPHA, MAX_STREAK_COPIES)
    n_copies = int(counts.sum())
    if n_copies == 0:
        return data
    out = np.empty(int(np.count_nonzero(counts == 0)) + n_copies, SEGMENT_DTYPE)
    reflect = image_px is not None
    cx, cy, width, height = (float(v) for v in image_px) if reflect else (0.0, 0.0, 0.0, 0.0)
    _write(words, f32, counts, float(fx), float(fy), cx, cy, width, height, reflect, MIN_SPLAT_RADIUS_PX,
           float(STREAK_COPY_AREA_FOOTPRINTS), out.view(np.uint32).reshape(-1, _WORDS),
           out.view(np.float32).reshape(-1, _WORDS))  # fmt: skip
    return out
