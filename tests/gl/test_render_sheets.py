"""Water-sheet (crown) triangles: GL rasterisation vs ray-triangle intersection in numpy."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import assert_pass_close

from compositor.errors import SettingsError
from compositor.gl.reference import pixel_centres, triangles_numpy


def _edge_distance_px(camera, vertices):
    """Distance of every pixel centre to the nearest projected triangle edge, (H, W)."""
    x, y = pixel_centres(camera)
    q = np.stack([x, y], -1)
    best = np.full(x.shape, np.inf)
    for tri in vertices:
        p = camera.project(tri)
        for i in range(3):
            a, b = p[i], p[(i + 1) % 3]
            ab = b - a
            t = np.clip(((q - a) @ ab) / (ab @ ab), 0, 1)
            best = np.minimum(best, np.linalg.norm(q - (a + t[..., None] * ab), axis=-1))
    return best


def _random_sheets(rng, k):
    centre = np.c_[rng.uniform(-0.4, 0.4, (k, 2)), rng.uniform(0.8, 3.0, k)]
    centre[:, :2] *= centre[:, 2:3]
    vertices = centre[:, None, :] + rng.normal(0, 0.25, (k, 3, 3))
    vertices[..., 2] = np.maximum(vertices[..., 2], 0.3)
    return vertices, rng.uniform(0.2, 2.0, (k, 3)), rng.uniform(0.05, 0.6, k)


def test_sheets_match_numpy_reference(renderer, camera):
    rng = np.random.default_rng(15)
    vertices, radiance, alpha = _random_sheets(rng, 25)
    depth = np.full((camera.height, camera.width), 1.6)
    depth[:, :25] = np.nan
    renderer.set_scene_depth(depth)
    gl = renderer.render_triangles(vertices, radiance, alpha)
    ref = triangles_numpy(vertices, radiance, alpha, camera, depth)
    # GL snaps vertices to its sub-pixel grid: pixel centres within 0.02 px of an edge may
    # fall either side; everywhere else the two must agree exactly (up to float32)
    clear = _edge_distance_px(camera, vertices) > 0.02
    assert clear.mean() > 0.9 and ref[..., 3].sum() > 50.0
    assert_pass_close("sheets", gl[clear], ref[clear])


def test_sheet_crossing_the_near_plane_is_clipped(renderer, camera):
    vertices = np.array([[[-0.5, -0.3, 0.01], [0.6, -0.2, 2.0], [-0.2, 0.6, 2.0]]])
    gl = renderer.render_triangles(vertices, np.ones((1, 3)), np.array([0.5]))
    ref = triangles_numpy(vertices, np.ones((1, 3)), np.array([0.5]), camera, None)
    # the clipped triangle's new edges are not projected input edges: allow a few pixel
    # centres that lie on GL's snapped edges to fall either side
    assert ref[..., 3].sum() > 100
    assert np.count_nonzero(np.abs(gl[..., 3] - ref[..., 3]) > 1e-6) <= 3


def test_sheets_add_without_clamping(renderer, camera):
    tri = np.array([[-0.3, -0.3, 1.0], [0.3, -0.3, 1.0], [0.0, 0.3, 1.0]])
    vertices = np.stack([tri, tri + [0, 0, 0.01], tri + [0, 0, 0.02]])
    out = renderer.render_triangles(vertices, np.full((3, 3), 2.0), np.array([0.5, 0.4, 0.3]))
    assert out[..., 3].max() == pytest.approx(1.2)  # both walls of a crown add up, no clamp
    assert out[..., 0].max() == pytest.approx(2.4)
    depth = np.full((camera.height, camera.width), 1.005)  # only the first sheet is in front
    renderer.set_scene_depth(depth)
    out = renderer.render_triangles(vertices, np.full((3, 3), 2.0), np.array([0.5, 0.4, 0.3]))
    assert out[..., 3].max() == pytest.approx(0.5)


def test_sheet_shapes_are_checked(renderer):
    with pytest.raises(SettingsError, match=r"\(K, 3, 3\)"):
        renderer.render_triangles(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(SettingsError, match="radiance"):
        renderer.render_triangles(np.zeros((2, 3, 3)), np.zeros((3, 3)), np.zeros(2))
    assert not renderer.render_triangles(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0)).any()
