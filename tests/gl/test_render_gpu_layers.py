"""Layers left on the GL side (GpuLayer): the same composite as the read-back layers, no numpy."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import (
    assert_pass_close,
    ballistic_droplets,
    constant_textures,
    disc_sprite,
    random_streaks,
)

from compositor.errors import SettingsError
from compositor.gl import DropletBatch, GpuLayer
from compositor.gl.renderer import merge_over


def _subpixel_droplets(camera, rng, n=600, z=4.0):
    xy_px = rng.uniform(3, [camera.width - 3, camera.height - 3], (n, 2))
    pos = np.c_[(xy_px - [camera.cx, camera.cy]) / camera.fx * z, np.full(n, z)][None]
    radius = rng.uniform(0.007, 0.03, n)  # 0.1 .. 0.45 px at 4 m: merged into point energies
    return DropletBatch(
        np.repeat(pos, 3, axis=0).astype(np.float32),
        radius.astype(np.float32),
        rng.uniform(0.5, 1.0, n).astype(np.float32),
    )


def _both_droplets(camera, rng):
    big = ballistic_droplets(rng, 30, 3, radius_m=(0.02, 0.05), speed_m_s=2.0)
    small = _subpixel_droplets(camera, rng)
    assert big.radius_m.size == 30  # the first 30 droplets are drawn as sprites
    pos = np.concatenate([big.positions_cam_m, small.positions_cam_m], axis=1)
    return DropletBatch(
        pos.astype(np.float32),
        np.concatenate([big.radius_m, small.radius_m]).astype(np.float32),
        np.concatenate([big.weight, small.weight]).astype(np.float32),
    )


def _scene(renderer, camera, rng):
    sprite = disc_sprite(16, [1.4, 1.1, 0.8])
    sprite[..., :3] *= rng.uniform(0.5, 1.5, (16, 16, 1))
    renderer.set_droplet_sprite(sprite)
    renderer.set_streak_textures(constant_textures([0.9, 1.0, 1.2], layers=2))
    depth = np.full((camera.height, camera.width), 3.0)
    depth[:, 40:] = np.inf  # the left of the image is a wall at 3 m, in front of the 4 m droplets
    renderer.set_scene_depth(depth)
    background = rng.uniform(0.0, 2.0, (camera.height, camera.width, 3)).astype(np.float32)
    a = rng.uniform(0.0, 0.6, (camera.height, camera.width, 1))
    fog = np.concatenate([a * [0.7, 0.75, 0.8], a], -1).astype(np.float32)
    return background, fog


def test_gpu_layers_composite_like_the_read_back_layers(renderer, camera):
    rng = np.random.default_rng(8)
    background, fog = _scene(renderer, camera, rng)
    streaks = random_streaks(rng, 60, layers=2)
    droplets = _both_droplets(camera, rng)
    # read-back path: rain over fog merged in numpy (as the pipeline's layers are), splash
    rain = renderer.render_streaks(streaks)
    splash = renderer.render_droplets(droplets, merge_subpixel=True)
    assert splash[..., 3].sum() > 1.0 and rain[..., 3].sum() > 1.0
    expected = renderer.composite(background, [merge_over([rain, fog]), splash])
    # GL side: three layers, fog uploaded once, point energies added by the composite shader
    g_rain = renderer.render_streaks(streaks, keep_on_gpu=True)
    g_fog = renderer.upload_layer("fog", fog)
    g_splash = renderer.render_droplets(droplets, merge_subpixel=True, keep_on_gpu=True)
    assert isinstance(g_rain, GpuLayer) and g_splash.with_points and not g_rain.with_points
    got = renderer.composite(background, [g_rain, g_fog, g_splash])
    assert_pass_close("composite", got, expected)
    # the check has teeth: without the merged droplets (no point energies) the picture differs
    big = DropletBatch(droplets.positions_cam_m[:, :30], droplets.radius_m[:30], droplets.weight[:30])
    g_big = renderer.render_droplets(big, keep_on_gpu=True)
    assert not g_big.with_points
    without_points = renderer.composite(background, [g_rain, g_fog, g_big])
    assert np.abs(without_points - expected).max() > 0.01


def test_gpu_layers_mix_with_arrays_and_keep_the_order(renderer, camera):
    rng = np.random.default_rng(9)
    background, fog = _scene(renderer, camera, rng)
    streaks = random_streaks(rng, 60, layers=2)
    rain = renderer.render_streaks(streaks)
    expected = renderer.composite(background, [fog, rain])
    got = renderer.composite(background, [fog, renderer.render_streaks(streaks, keep_on_gpu=True)])
    assert_pass_close("composite", got, expected)
    swapped = renderer.composite(background, [rain, renderer.upload_layer("fog", fog)])
    assert np.abs(swapped - expected).max() > 0.01


def test_a_stale_gpu_layer_is_refused(renderer, camera):
    rng = np.random.default_rng(10)
    background, _ = _scene(renderer, camera, rng)
    first = renderer.render_streaks(random_streaks(rng, 10), keep_on_gpu=True)
    renderer.render_streaks(random_streaks(rng, 10), keep_on_gpu=True)  # draws over it
    with pytest.raises(SettingsError, match="stale"):
        renderer.composite(background, [first])
    with pytest.raises(SettingsError, match="belongs to the render passes"):
        renderer.upload_layer("rain", np.zeros((camera.height, camera.width, 4), np.float32))
