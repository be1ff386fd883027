"""Occlusion culling of streak instances before GL (``gl._occlusion``): exact, not a guess.

A scene of walls and a far background, rain in front of, beside and behind them (thin and
thinned far drops, near ones with long paths, some leaving the image). The culled pass must
be the unculled one to the bit (a culled segment would only have been discarded fragment by
fragment), while culling a large share of the instances; a cull against a scene assumed 5 %
nearer than it is must change the image (so the equality can fail), and the tile maxima are
checked against a direct per-tile maximum.
"""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import constant_textures, streak_batch

from compositor.gl import Renderer
from compositor.gl._occlusion import OCCLUSION_TILE_PX, cull_hidden_segments, depth_tile_maxima
from compositor.gl.streaks import split_streaks
from compositor.gl.targets import occlusion_depth
from compositor.scene.camera import Intrinsics


@pytest.fixture(scope="module")
def wall_renderer(ctx, streak_raster):
    """200x120 (fx = 173 px): large enough for several 16-px tiles and a wall's edge."""
    r = Renderer(Intrinsics.from_fov(200, 120, 60.0), ctx, streak_raster=streak_raster)
    r.set_streak_textures(constant_textures([0.6, 0.7, 0.8]))
    yield r
    r.release()


def _walls(k):
    """A wall 4 m away on the left, one at 9 m in the middle, sky on the right, a road below."""
    z = np.full((k.height, k.width), 40.0, np.float32)
    z[:, : k.width // 3] = 4.0
    z[: k.height // 2, k.width // 3 : 2 * k.width // 3] = 9.0
    z[:, 5 * k.width // 6 :] = np.nan  # sky: never occludes
    rows = np.arange(k.height)[:, None]
    z = np.where(rows > 0.8 * k.height, np.float32(3.0), z)  # the road close by at the bottom
    return z


def _rain(k, rng, n):
    """n drops 1-60 m away, some thinned (weights up to 400), some crossing the image edge."""
    z = rng.uniform(1.0, 60.0, n)
    px = rng.uniform(-0.1 * k.width, 1.1 * k.width, n)
    py = rng.uniform(-0.1 * k.height, 1.1 * k.height, n)
    start = np.c_[(px - k.cx) * z / k.fx, (py - k.cy) * z / k.fy, z]
    end = start + np.c_[rng.normal(0, 0.05, n), np.full(n, 9.0 / 48.0), rng.normal(0, 0.3, n)]
    radius = rng.uniform(0.0005, 0.003, n)
    weight = np.where(z > 20.0, rng.uniform(1.0, 400.0, n), 1.0)
    return streak_batch(start, end, radius, 0, weight)


def test_depth_tile_maxima_are_each_tiles_largest_depth():
    rng = np.random.default_rng(3)
    z = rng.uniform(1.0, 50.0, (37, 53)).astype(np.float32)
    t = OCCLUSION_TILE_PX
    tiles = depth_tile_maxima(z)
    assert tiles.shape == (3, 4)
    for r in range(tiles.shape[0]):
        for c in range(tiles.shape[1]):
            assert tiles[r, c] == z[r * t : (r + 1) * t, c * t : (c + 1) * t].max()


def test_culled_streaks_give_the_same_image_to_the_bit(wall_renderer):
    """The pass with the hidden segments culled equals the pass of every segment, bit for bit,
    and the cull removes at least a third of the instances (the walls hide much of the rain)."""
    r = wall_renderer
    k = r.intrinsics
    r.set_scene_depth(_walls(k))
    batch = _rain(k, np.random.default_rng(17), 4000)
    every = split_streaks(batch, k)
    culled = split_streaks(batch, k, depth_tiles=depth_tile_maxima(occlusion_depth(_walls(k))))
    assert culled.data.shape[0] < 0.67 * every.data.shape[0]
    full = r.render_streaks(every).copy()
    assert full[..., 3].sum() > 20.0  # rain is drawn in front of the walls and in the sky (43)
    np.testing.assert_array_equal(r.render_streaks(culled), full)
    # what render_streaks does with a batch (its own tile maxima) is the same image
    np.testing.assert_array_equal(r.render_streaks(batch), full)


def test_the_equality_catches_a_cull_against_a_nearer_scene(wall_renderer):
    """Companion: tile maxima 5 % nearer than the scene cull drops that are visible."""
    r = wall_renderer
    k = r.intrinsics
    r.set_scene_depth(_walls(k))
    batch = _rain(k, np.random.default_rng(17), 4000)
    full = r.render_streaks(split_streaks(batch, k)).copy()
    nearer = 0.95 * depth_tile_maxima(occlusion_depth(_walls(k)))
    wrong = r.render_streaks(split_streaks(batch, k, depth_tiles=nearer))
    assert not np.array_equal(wrong, full)


def test_segments_outside_the_image_are_culled_and_those_crossing_it_kept(camera):
    k = camera
    z = 5.0
    inside = [(0.0, 0.0, z), (0.0, 0.2, z)]
    crossing = [((k.width + 2 - k.cx) * z / k.fx, 0.0, z), ((-4 - k.cx) * z / k.fx, 0.0, z)]  # spans it
    outside = [((k.width + 30 - k.cx) * z / k.fx, 0.0, z), ((k.width + 30 - k.cx) * z / k.fx, 0.2, z)]
    batch = streak_batch([inside[0], crossing[0], outside[0]], [inside[1], crossing[1], outside[1]], 0.002)
    data = split_streaks(batch, k).data
    tiles = depth_tile_maxima(np.full((k.height, k.width), 3.0e38, np.float32))
    kept = cull_hidden_segments(data, k.fx, k.fy, k.cx, k.cy, k.width, k.height, tiles)
    assert kept.shape[0] == 2
    np.testing.assert_array_equal(kept["start"], data["start"][:2])


def test_a_given_occlusion_depth_is_held_as_it_is_and_draws_the_same(wall_renderer):
    """``set_scene_depth(depth, occlusion=...)`` (what FrameRenderer passes: the occlusion depth
    and tile maxima it keeps for its CPU passes) holds those arrays, not a second copy (issue
    17's peak memory), and draws what the depth alone draws; a wrong occlusion depth is refused."""
    r = wall_renderer
    k = r.intrinsics
    batch = _rain(k, np.random.default_rng(17), 4000)
    r.set_scene_depth(_walls(k))
    own = r.render_streaks(batch).copy()
    z = occlusion_depth(_walls(k))
    tiles = depth_tile_maxima(z)
    r.set_scene_depth(_walls(k), occlusion=(z, tiles))
    assert r._scene_z is z and r._depth_tiles is tiles
    np.testing.assert_array_equal(r.render_streaks(batch), own)
    with pytest.raises(ValueError, match="occlusion depth"):
        r.set_scene_depth(_walls(k), occlusion=(z.astype(np.float64), tiles))
