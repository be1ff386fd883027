"""The composite on the CPU (compositor.gl._cpu_composite, ``Renderer(composite_on="cpu")``).

The kernel repeats the numpy reference's arithmetic in its order and precision (float32
texels and point energies, float64 "over", the float32 result, encoded by the reference's own
8-bit table for codes), so it is held to the reference's floats and codes *exactly*: no BLAS,
no fused or reordered operations (numba's default, no fastmath) stand between them. Against
the GL shader (float32, the curve evaluated by ``pow``) the contract is float32 rounding and a
code at rounding boundaries, as ``composite`` and ``composite_encoded`` document.
"""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import both_droplets, layered_scene, random_streaks

from compositor.errors import SettingsError
from compositor.gl import Renderer
from compositor.gl._cpu_composite import over_pixels
from compositor.gl._prep import add_point_energies
from compositor.gl.reference import composite_encoded_numpy, over_numpy
from compositor.io._transfer import _table, _u8_encode_table

H, W = 37, 53


def _layer(rng, coverage: float) -> np.ndarray:
    """A premultiplied layer that covers ``coverage`` of the pixels (the rest exactly 0), with
    an unclamped block (a > 1), a negative texel (filtering can make one) and a NaN."""
    a = rng.uniform(0.0, 1.0, (H, W, 1)) ** 2
    rgb = rng.uniform(0.0, 3.0, (H, W, 3)) * a
    layer = np.concatenate([rgb, a], -1).astype(np.float32)
    layer[rng.random((H, W)) > coverage] = 0.0
    layer[:4, :6, 3] = rng.uniform(1.0, 4.0, (4, 6))
    layer[5, 5] = [-0.01, 0.2, 0.1, 0.3]
    layer[6, 7, 1] = np.nan
    return layer


def _kernel(background, layers, transfer, points_layer=-1, energy=None, rgba=None):
    """over_pixels of 8-bit codes into codes, or (``transfer`` None) of linear float32 into floats."""
    spare = np.zeros((1, 1, 4), np.float32)
    slots = list(layers) + [spare] * (4 - len(layers))
    out = np.empty(background.shape, np.uint8 if transfer else np.float32)
    return over_pixels(
        background,
        _table(8, transfer) if transfer else None,
        *slots,
        len(layers),
        points_layer,
        np.zeros((1, 1), np.float32) if energy is None else energy,
        np.zeros(4, np.float32) if rgba is None else rgba,
        _u8_encode_table(transfer) if transfer else None,
        out,
    )


@pytest.mark.parametrize("transfer", ["srgb", "rec709", "linear"])
@pytest.mark.parametrize("n_layers", [0, 1, 2, 3, 4])
def test_the_kernel_gives_the_reference_codes(transfer, n_layers):
    rng = np.random.default_rng(100 + n_layers)
    codes = rng.integers(0, 256, (H, W, 3)).astype(np.uint8)
    layers = [_layer(rng, c) for c in (0.3, 1.0, 0.05, 0.6)[:n_layers]]
    got = _kernel(codes, layers, transfer)
    np.testing.assert_array_equal(got, composite_encoded_numpy(codes, layers, transfer))
    if n_layers:  # the layers changed the frame, so the equality is not that of two plates
        assert np.count_nonzero(got != codes) > 0.2 * got.size


@pytest.mark.parametrize("n_layers", [0, 1, 3, 4])
def test_the_kernel_gives_the_reference_floats(n_layers):
    rng = np.random.default_rng(200 + n_layers)
    background = rng.uniform(-0.1, 4.0, (H, W, 3)).astype(np.float32)
    layers = [_layer(rng, c) for c in (0.3, 1.0, 0.05, 0.6)[:n_layers]]
    got = _kernel(background, layers, None)
    expected = over_numpy(background, layers).astype(np.float32)
    np.testing.assert_array_equal(got, expected)
    if n_layers:
        assert np.count_nonzero(got != background) > 0.2 * got.size


@pytest.mark.parametrize("points_layer", [0, 1, 2])
def test_point_energies_are_added_to_their_layer_before_its_clamp(points_layer):
    rng = np.random.default_rng(7)
    codes = rng.integers(0, 256, (H, W, 3)).astype(np.uint8)
    layers = [_layer(rng, c) for c in (0.3, 1.0, 0.05)]
    energy = np.where(rng.random((H, W)) < 0.2, rng.uniform(0.0, 3.0, (H, W)), 0.0).astype(np.float32)
    rgba = np.array([0.35, 0.3, 0.25, 0.55], np.float32)
    got = _kernel(codes, layers, "srgb", points_layer, energy, rgba)
    with_points = [x.copy() for x in layers]
    add_point_energies(energy, rgba, with_points[points_layer])
    np.testing.assert_array_equal(got, composite_encoded_numpy(codes, with_points, "srgb"))
    # companion: the points belong to one layer; given to the one behind it, the frame differs
    other = [x.copy() for x in layers]
    add_point_energies(energy, rgba, other[(points_layer + 1) % 3])
    assert np.count_nonzero(got != composite_encoded_numpy(codes, other, "srgb")) > 20


def test_the_kernel_keeps_the_order_and_untouched_codes():
    rng = np.random.default_rng(8)
    codes = (np.arange(H * W * 3) % 256).astype(np.uint8).reshape(H, W, 3)
    empty = np.zeros((H, W, 4), np.float32)
    np.testing.assert_array_equal(_kernel(codes, [empty, empty], "srgb"), codes)  # every code
    front, back = _layer(rng, 1.0), _layer(rng, 1.0)
    assert (
        np.count_nonzero(_kernel(codes, [front, back], "srgb") != _kernel(codes, [back, front], "srgb")) > 100
    )


def test_composite_on_is_checked_and_auto_follows_the_gl(ctx, camera):
    from compositor.gl.context import is_software_renderer

    with Renderer(camera, ctx) as r:
        assert r.composite_on == ("cpu" if is_software_renderer(ctx) else "gl")
    with pytest.raises(SettingsError, match="composite_on"):
        Renderer(camera, ctx, composite_on="vulkan")


def _pipeline_layers(r, camera, rng):
    """The pipeline's three layers as GpuLayers: CPU-rasterised rain, an uploaded fog, and GL-drawn
    splashes with their point energies; and the same three read back (alpha clamped)."""
    _, fog = layered_scene(r, camera, rng)
    streaks = random_streaks(rng, 60, layers=2)
    droplets = both_droplets(camera, rng)
    read_back = [r.render_streaks(streaks), fog, r.render_droplets(droplets, merge_subpixel=True)]
    kept = [
        r.render_streaks(streaks, keep_on_gpu=True),
        r.upload_layer("fog", fog),
        r.render_droplets(droplets, merge_subpixel=True, keep_on_gpu=True),
    ]
    return kept, read_back


def test_gpu_layers_composited_on_the_cpu(ctx, camera):
    """The CPU composite of the pipeline's GpuLayers (the rain and fog kept on the CPU, the
    splashes read back with their point energies) against the reference of the read-back
    layers, and against the GL shader composite of the same GpuLayers."""
    rng = np.random.default_rng(11)
    plate = rng.integers(0, 256, (camera.height, camera.width, 3)).astype(np.uint8)
    with Renderer(camera, ctx, streak_raster="cpu", composite_on="cpu") as r:
        kept, read_back = _pipeline_layers(r, camera, rng)
        assert "rain" in r._host_layers and "fog" in r._host_layers and "splash" not in r._host_layers
        got = r.composite_encoded(plate, kept, "srgb")
        expected = composite_encoded_numpy(plate, read_back, "srgb")
        # the read-back layers were clamped in float32 (clamp_alpha_inplace), the kernel clamps
        # in float64: a code apart at most, at the few pixels with a > 1 on a rounding boundary
        diff = np.abs(got.astype(int) - expected)
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 0.002 * diff.size
        assert np.count_nonzero(got != plate) > 0.3 * got.size  # rain, fog and splashes drawn
        # the GL shader composites the same GpuLayers (the CPU ones uploaded now, once)
        r.composite_on = "gl"
        shader = r.composite_encoded(plate, kept, "srgb")
        assert r._host_uploaded == {"rain", "fog"}
        diff = np.abs(shader.astype(int) - got)
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 0.01 * diff.size
        # the float composite of the same GpuLayers, against the read-back layers' reference
        linear = np.random.default_rng(13).uniform(0.0, 2.0, plate.shape).astype(np.float32)
        floats = r.composite(linear, kept)
        reference = over_numpy(linear, read_back)  # (clamped in float32 there, see above)
        assert np.abs(floats - reference).max() < 1e-5
        # companion: without the splash layer's point energies the frame is not within that
        r.composite_on = "cpu"
        r._points_energy = np.zeros_like(r._points_energy)
        assert np.count_nonzero(r.composite_encoded(plate, kept, "srgb") != got) > 10


def test_gl_drawn_streaks_and_a_cpu_side_fog(ctx, camera):
    """With the streaks drawn by GL, the CPU composite reads their target back; a layer kept on
    the CPU (upload_layer) is uploaded when a GL pass reads it (the shader's float composite)."""
    rng = np.random.default_rng(12)
    plate = rng.integers(0, 256, (camera.height, camera.width, 3)).astype(np.uint8)
    with Renderer(camera, ctx, streak_raster="gl", composite_on="cpu") as r:
        background, fog = layered_scene(r, camera, rng)
        streaks = random_streaks(rng, 60, layers=2)
        rain = r.render_streaks(streaks)  # read back, alpha clamped
        kept = [r.render_streaks(streaks, keep_on_gpu=True), r.upload_layer("fog", fog)]
        assert set(r._host_layers) == {"fog"}  # the rain is in its GL target
        got = r.composite_encoded(plate, kept, "rec709")
        diff = np.abs(got.astype(int) - composite_encoded_numpy(plate, [rain, fog], "rec709"))
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 0.002 * diff.size
        assert np.count_nonzero(got != plate) > 0.3 * got.size
        on_cpu = r.composite(background, kept[1:])
        assert not r._host_uploaded
        r.composite_on = "gl"  # the shader reads the CPU-side fog: uploaded now
        np.testing.assert_allclose(r.composite(background, kept[1:]), on_cpu, rtol=0, atol=1e-6)
        assert r._host_uploaded == {"fog"}
        np.testing.assert_allclose(r.composite(background, [fog]), on_cpu, rtol=0, atol=1e-6)


def test_two_layers_with_point_energies_are_refused(renderer, camera):
    """Only one layer of a composite carries the droplet pass's point energies, on GL and on
    the CPU (the session renderer runs both); a second one is a SettingsError, not a guess."""
    from dataclasses import replace

    h, w = camera.height, camera.width
    a = replace(renderer.upload_layer("a", np.zeros((h, w, 4), np.float32)), with_points=True)
    b = replace(renderer.upload_layer("b", np.zeros((h, w, 4), np.float32)), with_points=True)
    codes = np.zeros((h, w, 3), np.uint8)
    with pytest.raises(SettingsError, match="only one layer"):
        renderer.composite_encoded(codes, [a, b], "srgb")
    with pytest.raises(SettingsError, match="only one layer"):
        renderer.composite(np.zeros((h, w, 3), np.float32), [a, b])
    plain = [replace(a, with_points=False), replace(b, with_points=False)]
    assert renderer.composite(np.zeros((h, w, 3), np.float32), plain).shape == (h, w, 3)
