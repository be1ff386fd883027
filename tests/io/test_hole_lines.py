"""The compiled line estimates of hole filling against the numpy reference, bit for bit.

Both evaluate the same float64 expressions in the same order (``compositor.io._holes``), so
the filled depth must be identical, not close: a difference is a bug in the kernel's
search for a line's ends, its one-surface test or its tie-breaking.
"""

from __future__ import annotations

import numpy as np
import pytest

from compositor.io._holes import fill_depth_holes


def _same(a, b) -> bool:
    return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


def _scene(h: int, w: int, seed: int) -> np.ndarray:
    """A ground plane, a wall and a box: smooth surfaces and depth edges."""
    rows = np.arange(h, dtype=np.float64)[:, None] + 0.5
    ground = 1.6 * h / np.maximum(rows - 0.35 * h, 1e-3)
    z = np.where(rows > 0.4 * h, np.minimum(ground, 30.0), 30.0) * np.ones((1, w))
    z[int(0.3 * h) : int(0.7 * h), int(0.2 * w) : int(0.45 * w)] = 6.0  # a box face
    rng = np.random.default_rng(seed)
    return z * (1.0 + 0.002 * rng.standard_normal(z.shape))  # an estimator's noise


@pytest.mark.parametrize("seed", range(6))
def test_the_kernel_fills_as_the_reference_does(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(20, 120, 2)
    z = _scene(h, w, seed)
    holes = rng.random((h, w)) < rng.uniform(0.02, 0.3)  # speckle
    for y in rng.integers(0, h, h // 3):  # stereo occlusion strips beside the box's edges
        x = int(0.45 * w) + rng.integers(-3, 4)
        holes[y, max(x, 0) : x + rng.integers(2, 12)] = True
    holes[:, : rng.integers(0, 6)] = True  # a border strip the other view did not see
    sky = np.zeros((h, w), bool)
    sky[: rng.integers(0, h // 4)] = True  # sky at the top: ends searches, never filled
    holes &= ~sky
    kernel = fill_depth_holes(np.where(holes, np.nan, z), holes, sky=sky)
    reference = fill_depth_holes(np.where(holes, np.nan, z), holes, sky=sky, backend="numpy")
    assert _same(kernel, reference)
    assert np.isfinite(kernel[holes]).all()  # a real comparison: every hole got a value


def test_sparse_depth_needs_several_passes_and_matches():
    # LiDAR-like: 3 % of the pixels known; whole rows and columns of holes need the second pass
    rng = np.random.default_rng(11)
    z = _scene(64, 96, 11)
    holes = rng.random(z.shape) > 0.03
    holes[20:24] = True
    holes[:, 50:53] = True
    for edge in (0.1, 0.25, 0.6):
        kernel = fill_depth_holes(np.where(holes, np.nan, z), holes, edge_jump=edge)
        reference = fill_depth_holes(np.where(holes, np.nan, z), holes, edge_jump=edge, backend="numpy")
        assert _same(kernel, reference), edge


def test_companion_equality_sees_a_change_of_a_few_float32_ulps():
    # the filled depth is float32, so equality holds the kernel to the reference within its
    # rounding: depths changed by 1e-6 of themselves (about 17 float32 ulps) change the fill.
    # The kernel's discrete choices (one surface or an edge, which line, ties) are what the
    # random scenes above test: a wrong one moves a filled pixel by far more
    z = _scene(40, 60, 2)
    holes = np.zeros(z.shape, bool)
    holes[30, 10:20] = True
    holes[5:15, 40] = True
    a = fill_depth_holes(np.where(holes, np.nan, z), holes, backend="numpy")
    b = fill_depth_holes(np.where(holes, np.nan, z * (1.0 + 1e-6)), holes, backend="numpy")
    assert not _same(a[holes], b[holes])


@pytest.mark.parametrize("backend", ["kernel", "numpy"])
def test_both_refuse_holes_with_nothing_to_fill_from(backend):
    holes = np.ones((4, 5), bool)
    with pytest.raises(ValueError, match="no pixel with depth"):
        fill_depth_holes(np.full((4, 5), np.nan), holes, backend=backend)
    sky = np.ones((4, 5), bool)
    sky[1:3, 1:4] = False
    holes = ~sky
    z = np.full((4, 5), np.nan)
    z[0, 0] = 5.0
    sky[0, 0] = False
    with pytest.raises(ValueError, match="enclosed by sky"):
        fill_depth_holes(z, holes, sky=sky, backend=backend)


def test_an_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="backend"):
        fill_depth_holes(np.ones((2, 2)), np.zeros((2, 2), bool), backend="gpu")
