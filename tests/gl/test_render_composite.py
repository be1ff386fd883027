"""Compositing: premultiplied over in linear light, and the all-GL decode/over/encode path."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import assert_pass_close

from compositor.errors import SettingsError
from compositor.gl.reference import composite_encoded_numpy, over_numpy
from compositor.io._transfer import decode_integers, linear_to_srgb


def _layers(rng, camera, n=3):
    layers = []
    for _ in range(n):
        a = rng.uniform(0.0, 1.0, (camera.height, camera.width, 1)) ** 2
        rgb = rng.uniform(0.0, 3.0, (camera.height, camera.width, 3)) * a
        layers.append(np.concatenate([rgb, a], -1).astype(np.float32))
    layers[1][:5, :5, 3] = 2.5  # an unclamped pixel block: normalised before "over"
    return layers


def test_composite_matches_over_numpy(renderer, camera):
    rng = np.random.default_rng(1)
    background = rng.uniform(0, 4, (camera.height, camera.width, 3)).astype(np.float32)
    layers = _layers(rng, camera)
    gl = renderer.composite(background, layers)
    assert_pass_close("composite", gl, over_numpy(background, layers))
    # order matters: layers[0] is in front
    swapped = renderer.composite(background, layers[::-1])
    assert np.abs(swapped - gl).max() > 0.1


def test_composite_by_hand_for_one_pixel(renderer, camera):
    background = np.full((camera.height, camera.width, 3), 0.5, np.float32)
    front = np.zeros((camera.height, camera.width, 4), np.float32)
    back = np.zeros_like(front)
    front[0, 0] = [0.2, 0.2, 0.2, 0.25]
    back[0, 0] = [0.6, 0.0, 0.3, 0.5]
    out = renderer.composite(background, [front, back])
    expected = np.array([0.2, 0.2, 0.2]) + 0.75 * (np.array([0.6, 0.0, 0.3]) + 0.5 * 0.5)
    np.testing.assert_allclose(out[0, 0], expected, rtol=1e-6)
    np.testing.assert_array_equal(out[1:], background[1:])


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("transfer", ["srgb", "rec709", "linear"])
def test_composite_encoded_matches_numpy(renderer, camera, transfer, dtype):
    rng = np.random.default_rng(2)
    top = np.iinfo(dtype).max
    background = rng.integers(0, top + 1, (camera.height, camera.width, 3)).astype(dtype)
    layers = _layers(rng, camera, 2)
    gl = renderer.composite_encoded(background, layers, transfer)
    ref = composite_encoded_numpy(background, layers, transfer)
    diff = np.abs(gl.astype(int) - ref.astype(int))
    assert gl.dtype == dtype and gl.shape == background.shape
    assert diff.max() <= 1  # float32 pow in the shader vs numpy, at rounding boundaries
    assert np.count_nonzero(diff) <= 0.01 * diff.size
    # layers really change the frame (the check above is not trivially met)
    assert np.abs(ref.astype(int) - background.astype(int)).max() > top // 10


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("transfer", ["srgb", "rec709", "linear"])
def test_untouched_pixels_round_trip_exactly(renderer, camera, transfer, dtype):
    n = camera.height * camera.width * 3
    codes = np.linspace(0, np.iinfo(dtype).max, n).round() if dtype == np.uint16 else np.arange(n) % 256
    background = codes.reshape(camera.height, camera.width, 3).astype(dtype)
    empty = np.zeros((camera.height, camera.width, 4), np.float32)
    np.testing.assert_array_equal(renderer.composite_encoded(background, [empty], transfer), background)
    linear = decode_integers(background, transfer)
    np.testing.assert_array_equal(renderer.composite(linear, []), linear)


def test_encoded_over_is_done_in_linear_light(renderer, camera):
    """50 % white over black is linear 0.5, i.e. sRGB code 188, not the naive 128."""
    background = np.zeros((camera.height, camera.width, 3), np.uint8)
    layer = np.zeros((camera.height, camera.width, 4), np.float32)
    layer[...] = [0.5, 0.5, 0.5, 0.5]
    out = renderer.composite_encoded(background, [layer], "srgb")
    expected = int(np.floor(linear_to_srgb(np.float64(0.5)) * 255 + 0.5))
    assert expected == 188
    assert (out == expected).all()


def test_composite_checks_shapes_and_out(renderer, camera):
    h, w = camera.height, camera.width
    with pytest.raises(SettingsError, match="background"):
        renderer.composite(np.zeros((h, w + 1, 3)), [])
    with pytest.raises(SettingsError, match="layer 1"):
        renderer.composite(np.zeros((h, w, 3)), [np.zeros((h, w, 4)), np.zeros((h, w, 3))])
    with pytest.raises(SettingsError, match="uint8 or uint16"):
        renderer.composite_encoded(np.zeros((h, w, 3), np.float32), [])
    with pytest.raises(SettingsError, match="transfer"):
        renderer.composite_encoded(np.zeros((h, w, 3), np.uint8), [], "gamma22")
    out = np.empty((h, w, 3), np.float32)
    assert renderer.composite(np.ones((h, w, 3)), [], out=out) is out
    with pytest.raises(SettingsError, match="out must be"):
        renderer.composite(np.ones((h, w, 3)), [], out=np.empty((h, w, 3)))


def test_more_layers_than_the_shader_takes_at_once(renderer, camera):
    rng = np.random.default_rng(3)
    background = rng.uniform(0, 2, (camera.height, camera.width, 3)).astype(np.float32)
    layers = _layers(rng, camera, 7)
    assert_pass_close("composite", renderer.composite(background, layers), over_numpy(background, layers))
