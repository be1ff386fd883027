"""The thinned streaks' copies as one compiled pass (gl._copies) against the numpy version
(gl._prep.streak_copies, the rule's own implementation and the reference's).

Both do the same float64 operations on the same float32 inputs and round the copies' ends
to float32 alike; only their sines and cosines come from different libraries (libm, numpy's),
which may differ in the last bit of a float64 and so, rarely, move a copy's end by one
float32 rounding. So every field but the copies' ends must be equal, and the ends equal to
one float32 ulp (rtol 2**-23); on the scenes below they are equal to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from compositor.gl import _copies, _prep
from compositor.gl._prep import pack_segments
from compositor.gl.bench import synthetic_streaks
from compositor.scene.camera import Intrinsics

ULP32 = 2.0**-23


def _segments(n, seed, heavy_share=0.5, clipped=False):
    rng = np.random.default_rng(seed)
    batch = synthetic_streaks(rng, n)
    heavy = rng.random(n) < heavy_share
    batch.weight[heavy] = rng.uniform(1.0, 2e4, heavy.sum()).astype(np.float32)
    if clipped:  # some segments cross the near plane (v0, v1 not 0, 1: never copied)
        batch.start_cam_m[: n // 10, 2] = 0.01
    return pack_segments(batch.start_cam_m, batch.end_cam_m, batch.radius_m, batch.weight, batch.layer)


def _assert_same(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    for name in ("radius", "weight", "v0", "v1", "layer"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    for name in ("start", "end"):
        np.testing.assert_allclose(a[name], b[name], rtol=ULP32, atol=0, err_msg=name)


@pytest.mark.parametrize("image", [True, False])
@pytest.mark.parametrize("seed, clipped", [(1, False), (2, True)])
def test_the_compiled_copies_are_the_numpy_ones(seed, clipped, image):
    k = Intrinsics.from_fov(640, 360, 60.0)
    data = _segments(20_000, seed, clipped=clipped)
    image_px = (k.cx, k.cy, k.width, k.height) if image else None
    expected = _prep.streak_copies(data, k.fx, k.fy, image_px)
    got = _copies.streak_copies(data, k.fx, k.fy, image_px)
    assert len(expected) > len(data) + 10_000  # many copies
    _assert_same(got, expected)


def test_segments_without_copies_come_back_as_they_are():
    k = Intrinsics.from_fov(640, 360, 60.0)
    data = _segments(500, 3, heavy_share=0.0)
    data["weight"] = 1.0  # a drop of weight 1 is never copied
    assert _copies.streak_copies(data, k.fx, k.fy) is data
    empty = data[:0]
    assert _copies.streak_copies(empty, k.fx, k.fy) is empty


def test_the_comparison_catches_a_5_percent_error_in_the_copies_spread():
    k = Intrinsics.from_fov(640, 360, 60.0)
    data = _segments(5_000, 4)
    expected = _prep.streak_copies(data, k.fx, k.fy)
    from unittest import mock

    with mock.patch(
        "compositor.gl._copies.STREAK_COPY_AREA_FOOTPRINTS", 1.05**2 * _prep.STREAK_COPY_AREA_FOOTPRINTS
    ):
        got = _copies.streak_copies(data, k.fx, k.fy)
    with pytest.raises(AssertionError):
        _assert_same(got, expected)
