"""Streak pass: GL vs numpy reference, GN06 photometric energy, occlusion, geometry, clamps."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import assert_pass_close, constant_textures, random_streaks, streak_batch

from compositor.errors import SettingsError
from compositor.gl import Renderer
from compositor.gl._prep import MIN_SPLAT_RADIUS_PX, NEAR_PLANE_M
from compositor.gl.reference import clamp_alpha_numpy, streaks_numpy
from compositor.scene.camera import Intrinsics


def _scene_depth(camera):
    """Holes on the left, a surface at 3 m, a nearer one at 1.5 m across the bottom."""
    depth = np.full((camera.height, camera.width), 3.0)
    depth[:, :20] = np.nan
    depth[:5, 40:] = -1.0
    depth[30:, :] = 1.5
    return depth


def test_streaks_match_numpy_reference(renderer, camera):
    rng = np.random.default_rng(20070601)
    textures = rng.uniform(0.2, 2.0, (3, 8, 5, 3)).astype(np.float32)
    batch = random_streaks(rng, 80, layers=3)
    batch.end_cam_m[0, 2] = 0.02  # crosses the near plane
    batch.start_cam_m[1, 2] = -0.5  # starts behind the camera
    depth = _scene_depth(camera)
    renderer.set_streak_textures(textures)
    renderer.set_scene_depth(depth)
    gl = renderer.render_streaks(batch)
    ref = streaks_numpy(batch, camera, depth, textures)
    assert ref[..., 3].sum() > 5.0  # the scene is not trivially empty
    assert_pass_close("streaks", gl, ref)


def test_streaks_match_reference_with_non_square_pixels(ctx, streak_raster):
    camera = Intrinsics(40, 30, fx=40.0, fy=55.0, cx=19.3, cy=16.1)
    rng = np.random.default_rng(7)
    textures = rng.uniform(0.2, 2.0, (2, 6, 4, 3)).astype(np.float32)
    batch = random_streaks(rng, 40, layers=2)
    with Renderer(camera, ctx, streak_raster=streak_raster) as renderer:
        renderer.set_streak_textures(textures)
        gl = renderer.render_streaks(batch)
    ref = streaks_numpy(batch, camera, None, textures)
    assert ref[..., 3].sum() > 2.0
    assert_pass_close("streaks", gl, ref)


def _streak_energy(renderer, camera, start, end, radius_m, radiance=1.7, background=0.3):
    renderer.set_streak_textures(constant_textures(radiance))
    layer = renderer.render_streaks(streak_batch(start, end, radius_m))
    bg = np.full((camera.height, camera.width, 3), background, np.float32)
    beauty = renderer.composite(bg, [layer])
    return layer, float((beauty[..., 0] - background).sum())


def test_energy_invariant_matches_pi_r_squared(renderer, camera):
    """sum (C - B) = sum tau/T (E - B) = pi r_px^2 (E - B) for a drop at constant depth."""
    z, r = 2.0, 0.12  # r_px = 3.3 px
    layer, delta = _streak_energy(renderer, camera, [-0.21, -0.35, z], [0.15, 0.42, z], r)
    r_px = camera.fx * r / z
    expected = np.pi * r_px**2 * (1.7 - 0.3)
    assert delta == pytest.approx(expected, rel=0.01)
    assert float(layer[..., 3].sum()) == pytest.approx(np.pi * r_px**2, rel=0.01)
    # the same check with a radius 5 % off fails
    assert abs(delta / (np.pi * (1.05 * r_px) ** 2 * (1.7 - 0.3)) - 1.0) > 0.05


def test_energy_is_the_time_average_when_depth_changes(renderer, camera):
    """sum a = w pi fx fy r^2 integral_0^1 dt / z(t)^2 = w pi fx fy r^2 / (z0 z1)."""
    z0, z1, r = 1.5, 3.0, 0.12  # r_px 4.4 .. 2.2 px
    layer, _ = _streak_energy(renderer, camera, [-0.3, -0.3, z0], [0.4, 0.5, z1], r)
    expected = np.pi * camera.fx * camera.fy * r**2 / (z0 * z1)
    assert float(layer[..., 3].sum()) == pytest.approx(expected, rel=0.015)
    # what the constant-depth formula would give at the mid depth is clearly different
    assert abs(expected / (np.pi * camera.fx**2 * r**2 / 2.25**2) - 1.0) > 0.1


def test_subpixel_streak_keeps_its_energy(renderer, camera):
    z, r = 4.0, 0.004  # r_px = 0.055 px, drawn at 0.75 px
    layer, _ = _streak_energy(renderer, camera, [-1.9, -1.2, z], [1.7, 1.5, z], r)
    r_px = camera.fx * r / z
    assert r_px < 0.1 * MIN_SPLAT_RADIUS_PX
    assert float(layer[..., 3].sum()) == pytest.approx(np.pi * r_px**2, rel=0.02)
    assert layer[..., 3].max() < 0.01  # spread thinly, not lost and not clamped


def test_subpixel_static_drops_keep_their_energy_on_average(renderer, camera):
    """Pixel-centre sampling of 0.75 px discs is unbiased over random sub-pixel positions."""
    rng = np.random.default_rng(12)
    n, z = 1500, 5.0
    xy_px = rng.uniform(4, [60, 44], (n, 2))
    radius = rng.uniform(0.01, 0.04, n)  # r_px = 0.11 .. 0.44 px
    start = np.c_[(xy_px - [camera.cx, camera.cy]) / camera.fx * z, np.full(n, z)]
    renderer.set_streak_textures(constant_textures(1.0))
    layer = renderer.render_streaks(streak_batch(start, start, radius))
    r_px = camera.fx * radius / z
    total, expected = float(layer[..., 3].sum()), float(np.sum(np.pi * r_px**2))
    assert total == pytest.approx(expected, rel=0.03)
    assert abs(total / float(np.sum(np.pi * (1.05 * r_px) ** 2)) - 1.0) > 0.05  # 5 % off fails


def test_no_streak_pixel_where_the_scene_is_nearer(renderer, camera):
    depth = np.full((camera.height, camera.width), 30.0)
    depth[:, : camera.width // 2] = 1.0  # a wall at 1 m on the left half
    renderer.set_scene_depth(depth)
    renderer.set_streak_textures(constant_textures(1.0))
    rng = np.random.default_rng(3)
    n = 60
    z = rng.uniform(2.0, 10.0, n)
    x = rng.uniform(-0.6, 0.6, n) * z
    y = rng.uniform(-0.4, 0.3, n) * z
    start = np.c_[x, y, z]
    layer = renderer.render_streaks(streak_batch(start, start + [0.3, 0.6, 0.0], 0.02))
    alpha = layer[..., 3]
    assert alpha[:, : camera.width // 2].max() == 0.0
    assert alpha[:, camera.width // 2 :].sum() > 5.0
    # a drop in front of the wall (0.5 m) is drawn over it
    front = renderer.render_streaks(streak_batch([-0.1, -0.1, 0.5], [-0.1, 0.1, 0.5], 0.005))
    assert front[..., 3][:, : camera.width // 2].sum() > 1.0


def test_streak_length_and_angle_follow_the_projected_end_points(renderer, camera):
    """Second moments of tau/T: along L^2/12 + r^2/4, across r^2/4 (segment * disc)."""
    z, r = 3.0, 0.05
    start, end = np.array([-0.9, -0.5, z]), np.array([0.7, 0.6, z])
    renderer.set_streak_textures(constant_textures(1.0))
    alpha = renderer.render_streaks(streak_batch(start, end, r))[..., 3].astype(np.float64)
    y, x = np.mgrid[0 : camera.height, 0 : camera.width] + 0.5
    mass = alpha.sum()
    mx, my = (alpha * x).sum() / mass, (alpha * y).sum() / mass
    cov = np.cov(np.stack([x.ravel() - mx, y.ravel() - my]), aweights=alpha.ravel(), bias=True)
    evals, evecs = np.linalg.eigh(cov)
    r_px = camera.fx * r / z
    length_px = np.sqrt(12.0 * (evals[1] - r_px**2 / 4.0))
    p0, p1 = camera.project(start), camera.project(end)
    expected_length = float(np.hypot(*(p1 - p0)))
    expected_angle = np.degrees(np.arctan2(p1[1] - p0[1], p1[0] - p0[0]))
    angle = np.degrees(np.arctan2(evecs[1, 1], evecs[0, 1]))
    angle_diff = (angle - expected_angle + 90.0) % 180.0 - 90.0
    assert length_px == pytest.approx(expected_length, rel=0.02)
    assert abs(angle_diff) < 0.5
    assert np.sqrt(evals[0]) == pytest.approx(r_px / 2.0, rel=0.05)
    assert (mx, my) == pytest.approx(tuple((p0 + p1) / 2.0), abs=0.05)


def test_near_plane_clips_in_time(ctx, streak_raster):
    """A drop flying out of the lens along the axis: only the part with z >= near counts."""
    camera = Intrinsics.from_focal(64, 48, 200.0)
    z0, z1, r = 0.01, 0.6, 0.002
    with Renderer(camera, ctx, streak_raster=streak_raster) as renderer:
        renderer.set_streak_textures(constant_textures(1.0))
        alpha = renderer.render_streaks(streak_batch([0, 0, z0], [0, 0, z1], r))[..., 3]
        behind = renderer.render_streaks(streak_batch([0, 0, 0.01], [0.01, 0, 0.04], r))
    # integral over the part in front of pi f^2 r^2 / z(t)^2 dt, t from the plane to 1
    expected = np.pi * camera.fx**2 * r**2 * (1.0 / NEAR_PLANE_M - 1.0 / z1) / (z1 - z0)
    assert float(alpha.sum()) == pytest.approx(expected, rel=0.02)
    assert behind[..., 3].max() == 0.0


def test_alpha_above_one_is_normalised(renderer, camera):
    rng = np.random.default_rng(5)
    n = 12
    colours = rng.uniform(0.1, 3.0, (n, 3)).astype(np.float32)
    textures = np.broadcast_to(colours[:, None, None, :], (n, 4, 3, 3)).copy()
    renderer.set_streak_textures(textures)
    start = np.tile([0.02, -0.3, 2.0], (n, 1)) + rng.normal(0, 0.01, (n, 3)) * [1, 1, 0]
    end = start + [0.0, 0.1, 0.0]
    weights = rng.uniform(0.5, 1.0, n)
    together = renderer.render_streaks(streak_batch(start, end, 0.05, np.arange(n), weights))
    raw = sum(
        renderer.render_streaks(streak_batch(start[i], end[i], 0.05, i, weights[i])).astype(float)
        for i in range(n)
    )
    assert raw[..., 3].max() > 3.0  # the drops really pile up
    assert together[..., 3].max() == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(together, clamp_alpha_numpy(raw), atol=2e-5, rtol=1e-4)
    hot = raw[..., 3] > 1.0
    mean_colour = raw[hot][:, :3] / raw[hot][:, 3:4]
    np.testing.assert_allclose(together[hot][:, :3], mean_colour, rtol=1e-4)


def test_empty_and_invalid_batches(renderer):
    from compositor.gl import StreakBatch

    renderer.set_streak_textures(constant_textures(1.0, layers=2))
    assert not renderer.render_streaks(StreakBatch.empty()).any()
    nan_drop = streak_batch([np.nan, 0, 2], [0, 0, 2], 0.01)
    assert not renderer.render_streaks(nan_drop).any()
    with pytest.raises(SettingsError, match="layer"):
        renderer.render_streaks(streak_batch([0, 0, 2], [0, 0.1, 2], 0.01, layer=2))
    with pytest.raises(SettingsError, match=r"\(L, h, w, 3\)"):
        renderer.set_streak_textures(np.ones((4, 3, 3)))


def test_streaks_need_textures(ctx, camera):
    with Renderer(camera, ctx) as fresh, pytest.raises(SettingsError, match="set_streak_textures"):
        fresh.render_streaks(streak_batch([0, 0, 2], [0, 0.1, 2], 0.01))


def test_instance_buffer_grows_and_results_are_written_into_out(renderer, camera):
    rng = np.random.default_rng(9)
    textures = rng.uniform(0.2, 2.0, (2, 8, 5, 3)).astype(np.float32)
    renderer.set_streak_textures(textures)
    small = random_streaks(rng, 5, layers=2)
    big = random_streaks(rng, 1100, layers=2)  # more than the initial 1024 instances
    renderer.render_streaks(small)
    out = np.zeros((camera.height, camera.width, 4), np.float32)
    result = renderer.render_streaks(big, out=out)
    assert result is out
    assert_pass_close("streaks", out, streaks_numpy(big, camera, None, textures))
    again = renderer.render_streaks(small)
    assert_pass_close("streaks", again, streaks_numpy(small, camera, None, textures))


def test_texture_rows_run_along_the_exposure_and_columns_across(renderer, camera):
    """Row 0 = shutter open, last row = shutter close; column 0 = u = -1, which for a streak
    falling down the image is on the image's left (the appearance module's convention)."""
    textures = np.zeros((1, 2, 2, 3), np.float32)
    textures[0, 0, :, 0] = 1.0  # red at shutter open
    textures[0, 1, :, 2] = 1.0  # blue at shutter close
    textures[0, :, 0, 1] = 0.2  # dim green on the u = -1 side
    textures[0, :, 1, 1] = 1.0  # bright green on the u = +1 side
    renderer.set_streak_textures(textures)
    z, r = 2.0, 0.08  # r_px = 2.2 px
    layer = renderer.render_streaks(streak_batch([0.0, -0.6, z], [0.0, 0.6, z], r))
    colour = layer[..., :3] / np.maximum(layer[..., 3:4], 1e-12)
    covered = layer[..., 3] > 0.01
    cx = int(camera.cx)
    top, bottom = slice(6, 14), slice(34, 42)
    assert colour[top, cx - 1 : cx + 1, 0][covered[top, cx - 1 : cx + 1]].mean() > 0.7
    assert colour[bottom, cx - 1 : cx + 1, 2][covered[bottom, cx - 1 : cx + 1]].mean() > 0.7
    left = colour[16:32, cx - 2, 1][covered[16:32, cx - 2]]
    right = colour[16:32, cx + 1, 1][covered[16:32, cx + 1]]
    assert left.size and right.size and right.mean() > left.mean() + 0.3
