"""Layers left on the GL side (GpuLayer): the same composite as the read-back layers, no numpy."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import assert_pass_close, both_droplets, layered_scene, random_streaks

from compositor.errors import SettingsError
from compositor.gl import DropletBatch, GpuLayer
from compositor.gl.renderer import merge_over


def test_gpu_layers_composite_like_the_read_back_layers(renderer, camera):
    rng = np.random.default_rng(8)
    background, fog = layered_scene(renderer, camera, rng)
    streaks = random_streaks(rng, 60, layers=2)
    droplets = both_droplets(camera, rng)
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
    background, fog = layered_scene(renderer, camera, rng)
    streaks = random_streaks(rng, 60, layers=2)
    rain = renderer.render_streaks(streaks)
    expected = renderer.composite(background, [fog, rain])
    got = renderer.composite(background, [fog, renderer.render_streaks(streaks, keep_on_gpu=True)])
    assert_pass_close("composite", got, expected)
    swapped = renderer.composite(background, [rain, renderer.upload_layer("fog", fog)])
    assert np.abs(swapped - expected).max() > 0.01


def test_a_stale_gpu_layer_is_refused(renderer, camera):
    rng = np.random.default_rng(10)
    background, _ = layered_scene(renderer, camera, rng)
    first = renderer.render_streaks(random_streaks(rng, 10), keep_on_gpu=True)
    renderer.render_streaks(random_streaks(rng, 10), keep_on_gpu=True)  # draws over it
    with pytest.raises(SettingsError, match="stale"):
        renderer.composite(background, [first])
    with pytest.raises(SettingsError, match="belongs to the render passes"):
        renderer.upload_layer("rain", np.zeros((camera.height, camera.width, 4), np.float32))
