"""The compiled normals-and-areas pass against its numpy reference, bit for bit (issue 17).

Both do the same float64 operations in the same order, so their float32 results must be
identical, not merely close: any difference is a bug in the kernel's selection logic
(central / one-sided / no normal), not rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from compositor.scene.camera import Intrinsics, up_from_pitch
from compositor.scene.geometry import DEPTH_EDGE_RELATIVE_JUMP, backproject, normals_and_areas


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def _street_depth(w: int = 320, h: int = 180) -> tuple[np.ndarray, Intrinsics]:
    """Ground 1.6 m below a camera pitched 10 deg down, a wall at 12 m, a box on the ground,
    holes (NaN, +inf, 0) and a sky band: every branch of the selection."""
    intr = Intrinsics.from_fov(w, h, 70.0)
    rays = intr.rays()
    up = up_from_pitch(10.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = -1.6 / (rays @ up)
    ground[~(ground > 0)] = np.inf
    wall = 12.0 / rays[..., 2]
    z = np.minimum(ground, wall)
    z[h // 2 : h // 2 + 30, w // 4 : w // 4 + 40] = 5.0  # a box face
    z[: h // 6] = np.nan  # sky
    rng = np.random.default_rng(7)
    holes = rng.random(z.shape)
    z[holes < 0.01] = np.nan
    z[(holes >= 0.01) & (holes < 0.015)] = np.inf
    z[(holes >= 0.015) & (holes < 0.02)] = 0.0
    return z.astype(np.float32), intr


def test_the_kernel_gives_the_references_floats_on_a_street():
    depth, intr = _street_depth()
    points = backproject(depth, intr)
    n_k, a_k = normals_and_areas(points, depth)
    n_r, a_r = normals_and_areas(points, depth, backend="numpy")
    assert _same(n_k, n_r) and _same(a_k, a_r)
    assert np.isfinite(a_k).mean() > 0.6  # a real comparison: most pixels have a normal


@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (2, 2), (3, 70), (70, 3), (65, 130)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_kernel_gives_the_references_floats_on_random_depth(shape, dtype):
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    z = rng.uniform(0.5, 20.0, shape)
    z *= 1.0 + 0.4 * (rng.random(shape) < 0.2)  # jumps around the 25 % edge threshold
    u = rng.random(shape)
    z[u < 0.1] = np.nan
    z[(u >= 0.1) & (u < 0.12)] = np.inf
    z[(u >= 0.12) & (u < 0.14)] = 0.0
    points = rng.normal(size=(*shape, 3)) * np.where(np.isfinite(z), z, np.nan)[..., None]
    z, points = z.astype(dtype), points.astype(dtype)
    n_k, a_k = normals_and_areas(points, z)
    n_r, a_r = normals_and_areas(points, z, backend="numpy")
    assert _same(n_k, n_r) and _same(a_k, a_r)


def test_the_edge_threshold_is_the_references():
    depth, intr = _street_depth()
    points = backproject(depth, intr)
    for edge in (0.1, DEPTH_EDGE_RELATIVE_JUMP, 0.6):
        n_k, a_k = normals_and_areas(points, depth, edge_jump=edge)
        n_r, a_r = normals_and_areas(points, depth, edge_jump=edge, backend="numpy")
        assert _same(n_k, n_r) and _same(a_k, a_r)


def test_companion_bit_equality_sees_a_one_ulp_change():
    # the equality above is a strong test: one float32 ulp of depth on the wall changes the
    # reference's normals and areas there, so a kernel that rounded differently would fail it
    depth, intr = _street_depth()
    points = backproject(depth, intr)
    n_r, a_r = normals_and_areas(points, depth, backend="numpy")
    bumped = depth.copy()
    bumped[100, 200] = np.nextafter(bumped[100, 200], np.float32(np.inf))
    pts = backproject(bumped, intr)
    n_b, a_b = normals_and_areas(pts, bumped, backend="numpy")
    assert not _same(a_r, a_b)


def test_an_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="backend"):
        normals_and_areas(np.zeros((2, 2, 3)), np.ones((2, 2)), backend="gpu")
