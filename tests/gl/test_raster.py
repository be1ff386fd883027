"""The streak capsules rasterised on the CPU (``gl._raster``) against the capsule shaders.

The conftest's renderer fixtures already run every streak test (numpy reference, energy,
occlusion, geometry, clamps) with both rasters; here the two are compared with each other on
a frame-sized scene of many thin, far, thinned and spread streaks, which the tiny test
camera does not reach, and the pipeline's reuse of the CPU layer's buffers is checked.

Tolerances: both rasters evaluate the same coverage formula, GL in float32 and the kernel in
float64, each accumulating in float32, and llvmpipe filters textures in float (see
``gl.renderer``'s docstring). Pixel by pixel they differ by float32 rounding (~1e-7 of a
pixel's alpha) except where a fragment sits on a knife edge: a drop's depth within float32
rounding of the scene's (the occlusion test), or a pixel centre on the disc's boundary
(coverage ~0). So the summed alpha and radiance must agree to 1e-5 relative, the summed
absolute difference must stay under 2e-4 of the summed alpha, and only a handful of pixels
(at most 1e-4 of those covered) may differ by more than 1e-4 times max(1, alpha) (a pixel
under many overlapping drops, unclamped alpha ~10, sums ~100 float32 terms).
"""

from __future__ import annotations

import numpy as np
import pytest

from compositor.gl import Renderer, StreakBatch
from compositor.gl._raster import raster_segments
from compositor.gl.bench import synthetic_streaks
from compositor.gl.context import is_software_renderer
from compositor.gl.streaks import split_streaks
from compositor.scene.camera import Intrinsics

SUM_RTOL = 1.0e-5
L1_OVER_ALPHA = 2.0e-4
PIXEL_ATOL = 1.0e-4
OUTLIER_SHARE = 1.0e-4


@pytest.fixture(scope="module")
def frame_camera() -> Intrinsics:
    return Intrinsics.from_fov(480, 270, 60.0)


def _fields(b: StreakBatch):
    return b.start_cam_m, b.end_cam_m, b.radius_m, b.layer, b.weight


@pytest.fixture(scope="module")
def scene(frame_camera):
    """Streaks through a 0.25-40 m frustum, a fifth of them thinned (weight 3-40, as the drop
    field's far slabs), over a scene of a wall at 6 m on the right, a road rising to 3 m at
    the bottom, holes and sky; random streak textures."""
    k = frame_camera
    rng = np.random.default_rng(20070601)
    batch = synthetic_streaks(rng, 40_000)
    heavy = rng.random(len(batch)) < 0.2
    batch.weight[heavy] = rng.uniform(3.0, 40.0, heavy.sum()).astype(np.float32)
    # and a cluster of near, wide drops that overlap (alpha sums above 1: the clamp)
    n = 400
    start = np.c_[rng.uniform(-0.03, 0.03, (n, 2)), rng.uniform(0.8, 1.2, n)]
    end = start + [0.0, 0.08, 0.0]
    cluster = StreakBatch(
        start.astype(np.float32),
        end.astype(np.float32),
        rng.uniform(4e-3, 8e-3, n).astype(np.float32),
        rng.integers(0, 8, n).astype(np.int32),
        np.ones(n, np.float32),
    )
    batch = StreakBatch(
        *(np.concatenate([a, b]) for a, b in zip(_fields(batch), _fields(cluster), strict=True))
    )
    depth = np.full((k.height, k.width), np.inf, np.float32)
    depth[:, k.width // 2 :] = 6.0
    rows = np.arange(k.height)[:, None]
    depth = np.where(rows > 0.6 * k.height, 3.0 + 20.0 * (k.height - rows) / k.height, depth).astype(
        np.float32
    )
    depth[40:60, 100:140] = np.nan
    textures = rng.uniform(0.1, 2.0, (8, 16, 6, 3)).astype(np.float32)
    return batch, depth, textures


def _render(ctx, camera, raster, batch, depth, textures):
    with Renderer(camera, ctx, streak_raster=raster) as r:
        r.set_streak_textures(textures)
        r.set_scene_depth(depth)
        return r.render_streaks(batch)


def _unclamped(ctx, camera, raster, data, depth, textures):
    """The additive sum before the alpha clamp: the raster's own output."""
    from compositor.gl.targets import occlusion_depth

    if raster == "cpu":
        return raster_segments(data, textures, occlusion_depth(depth), camera)
    with Renderer(camera, ctx, streak_raster="gl") as r:
        r.set_streak_textures(textures)
        r.set_scene_depth(depth)
        r._begin_accumulation()
        r._draw_segments(data, r._streak_tex)
        return r._read_rgba(r._accum_fbo, None)


def _agreement(a, b):
    d = np.abs(a.astype(np.float64) - b)
    covered = np.count_nonzero(b[..., 3] > 0)
    return {
        "alpha": a[..., 3].sum(dtype=np.float64) / b[..., 3].sum(dtype=np.float64) - 1.0,
        "rgb": a[..., :3].sum(dtype=np.float64) / b[..., :3].sum(dtype=np.float64) - 1.0,
        "l1": d.sum() / b[..., 3].sum(dtype=np.float64),
        "outliers": np.count_nonzero(d.max(axis=-1) > PIXEL_ATOL * np.maximum(1.0, b[..., 3]))
        / max(covered, 1),
        "covered": covered,
    }


def _assert_agree(stats):
    assert stats["covered"] > 10_000  # a frame's worth of streaks
    assert abs(stats["alpha"]) < SUM_RTOL and abs(stats["rgb"]) < SUM_RTOL
    assert stats["l1"] < L1_OVER_ALPHA
    assert stats["outliers"] <= OUTLIER_SHARE


def test_the_cpu_raster_is_the_shaders_image_before_the_clamp(ctx, frame_camera, scene):
    batch, depth, textures = scene
    data = split_streaks(batch, frame_camera).data
    gl = _unclamped(ctx, frame_camera, "gl", data, depth, textures)
    cpu = _unclamped(ctx, frame_camera, "cpu", data, depth, textures)
    _assert_agree(_agreement(cpu, gl))


def test_the_cpu_raster_is_the_shaders_image_through_the_renderer(ctx, frame_camera, scene):
    batch, depth, textures = scene
    gl = _render(ctx, frame_camera, "gl", batch, depth, textures)
    cpu = _render(ctx, frame_camera, "cpu", batch, depth, textures)
    _assert_agree(_agreement(cpu, gl))
    assert np.count_nonzero(gl[..., 3] >= 0.999) > 0  # the clamp is exercised: some pixels saturate


@pytest.mark.parametrize("error", ["radius", "occlusion", "texture"])
def test_the_comparison_catches_a_5_percent_error(ctx, frame_camera, scene, error):
    batch, depth, textures = scene
    data = split_streaks(batch, frame_camera).data
    gl = _unclamped(ctx, frame_camera, "gl", data, depth, textures)
    bad = data.copy()
    bad_depth, bad_textures = depth, textures
    if error == "radius":
        bad["radius"] *= 1.05
    elif error == "occlusion":
        bad_depth = depth * 1.05
    else:
        bad_textures = textures.copy()
        bad_textures[:, :, :3] *= 1.05  # the first half of the streaks' columns
    cpu = _unclamped(ctx, frame_camera, "cpu", bad, bad_depth, bad_textures)
    with pytest.raises(AssertionError):
        _assert_agree(_agreement(cpu, gl))


def test_auto_rasterises_on_the_cpu_under_software_gl_only(ctx, camera):
    with Renderer(camera, ctx) as r:
        assert r.streak_raster == ("cpu" if is_software_renderer(ctx) else "gl")
    from compositor.errors import SettingsError

    with pytest.raises(SettingsError, match="streak_raster"):
        Renderer(camera, ctx, streak_raster="vulkan")
