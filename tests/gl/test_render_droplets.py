"""Droplet pass: sub-frame sprites and analytic paths vs numpy, and against each other."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import assert_pass_close, ballistic_droplets, disc_sprite
from scipy.ndimage import gaussian_filter

from compositor.errors import SettingsError
from compositor.gl import DropletBatch, Renderer
from compositor.gl._prep import droplet_segments
from compositor.gl.reference import droplets_numpy


def _textured_sprite(rng, size=12):
    sprite = disc_sprite(size, 1.0)
    sprite[..., :3] = rng.uniform(0.3, 2.5, (size, size, 3))
    return sprite


@pytest.mark.parametrize("mode", ["subframes", "analytic"])
def test_droplets_match_numpy_reference(renderer, camera, mode):
    rng = np.random.default_rng(62)
    sprite = _textured_sprite(rng)
    batch = ballistic_droplets(rng, 40, 6, speed_m_s=3.0)
    batch.positions_cam_m[:2, 0] = np.nan  # born during the exposure
    batch.positions_cam_m[4:, 1] = np.nan  # landed during the exposure
    batch.positions_cam_m[::2, 2] = np.nan  # a gappy one
    depth = np.full((camera.height, camera.width), 2.0)
    depth[:, :16] = np.inf
    depth[:10] = 0.0
    renderer.set_droplet_sprite(sprite)
    renderer.set_scene_depth(depth)
    gl = renderer.render_droplets(batch, mode)
    ref = droplets_numpy(batch, camera, depth, sprite, mode)
    assert ref[..., 3].sum() > 3.0
    assert_pass_close("droplets", gl, ref)


def test_subframes_and_analytic_agree(renderer, camera):
    """Same total energy, and the same image once blurred by ~ the sub-frame spacing."""
    rng = np.random.default_rng(2007)
    renderer.set_droplet_sprite(disc_sprite(16, [1.2, 0.9, 0.6]))
    batch = ballistic_droplets(rng, 12, 24, radius_m=(0.01, 0.025), speed_m_s=2.5)
    sub = renderer.render_droplets(batch, "subframes").astype(np.float64)
    ana = renderer.render_droplets(batch, "analytic").astype(np.float64)
    e_sub, e_ana = sub[..., :4].sum((0, 1)), ana[..., :4].sum((0, 1))
    assert e_sub[3] > 10.0
    np.testing.assert_allclose(e_ana, e_sub, rtol=0.03)
    blur_sub = gaussian_filter(sub[..., 3], 1.5)
    blur_ana = gaussian_filter(ana[..., 3], 1.5)
    assert np.abs(blur_ana - blur_sub).max() < 0.05 * blur_sub.max()
    # the check has teeth: droplets 5 % larger in one mode break the energy agreement
    bigger = DropletBatch(batch.positions_cam_m, batch.radius_m * 1.05, batch.weight)
    e_big = renderer.render_droplets(bigger, "analytic")[..., 3].sum()
    assert abs(e_big / e_sub[3] - 1.0) > 0.05


def test_nan_positions_are_skipped(renderer, camera):
    renderer.set_droplet_sprite(disc_sprite(16, 1.0))
    pos = np.full((8, 2, 3), np.nan, np.float32)
    pos[:, 1] = [0.1, 0.0, 1.5]  # a static droplet present for the whole exposure
    batch = DropletBatch(pos, np.array([0.02, 0.02], np.float32), np.ones(2, np.float32))
    full = renderer.render_droplets(batch)[..., 3].sum()
    pos[5:, 1] = np.nan  # now present for 5 of 8 sub-frames
    partial = renderer.render_droplets(DropletBatch(pos, batch.radius_m, batch.weight))
    assert partial[..., 3].sum() == pytest.approx(full * 5 / 8, rel=1e-5)
    analytic = renderer.render_droplets(DropletBatch(pos, batch.radius_m, batch.weight), "analytic")
    assert analytic[..., 3].sum() == pytest.approx(full * 5 / 8, rel=0.02)
    pos[:] = np.nan
    assert not renderer.render_droplets(DropletBatch(pos, batch.radius_m, batch.weight)).any()


def test_droplets_behind_the_scene_are_hidden(renderer, camera):
    rng = np.random.default_rng(4)
    renderer.set_droplet_sprite(disc_sprite(16, 1.0))
    batch = ballistic_droplets(rng, 30, 8)
    depth = np.full((camera.height, camera.width), 0.6)  # a surface in front of all droplets
    depth[:, 40:] = np.nan
    renderer.set_scene_depth(depth)
    for mode in ("subframes", "analytic"):
        alpha = renderer.render_droplets(batch, mode)[..., 3]
        assert alpha[:, :40].max() == 0.0
        assert alpha[:, 40:].sum() > 0.5


def test_subpixel_droplets_keep_their_energy(renderer, camera):
    """Static sub-pixel droplets (r_px 0.1..0.45) at random positions: sum a = sum w pi r_px^2."""
    rng = np.random.default_rng(31)
    n, z = 1200, 4.0
    xy_px = rng.uniform(3, [61, 45], (n, 2))
    pos = np.c_[(xy_px - [camera.cx, camera.cy]) / camera.fx * z, np.full(n, z)][None]
    radius = rng.uniform(0.007, 0.032, n)
    weight = rng.uniform(0.5, 1.0, n)
    sprite = disc_sprite(16, 1.0)
    renderer.set_droplet_sprite(sprite)
    batch = DropletBatch(
        np.repeat(pos, 2, axis=0).astype(np.float32), radius.astype(np.float32), weight.astype(np.float32)
    )
    expected = float(np.sum(weight * np.pi * (camera.fx * radius / z) ** 2))
    sprite_area = 4.0 * sprite[..., 3].mean() / np.pi  # 1 for an exact disc
    for mode in ("subframes", "analytic"):
        total = float(renderer.render_droplets(batch, mode)[..., 3].sum())
        area = sprite_area if mode == "subframes" else 1.0
        assert total == pytest.approx(expected * area, rel=0.03), mode
        assert abs(total / (expected * area * 1.05**2) - 1.0) > 0.05  # 5 % larger radius fails


def test_analytic_segments_carry_each_sample_s_share_of_the_exposure():
    rng = np.random.default_rng(8)
    pos = rng.normal(0, 1, (10, 5, 3))
    pos[:3, 0] = np.nan
    pos[[1, 4, 5, 6], 1] = np.nan
    pos[:, 2] = np.nan
    pos[[0, 2, 4, 6, 8], 3] = np.nan
    weight = np.array([1.0, 0.5, 2.0, 1.0, 0.25])
    start, end, radius, w = droplet_segments(pos, np.full(5, 0.01), weight)
    valid_per_droplet = np.isfinite(pos).all(2).sum(0)
    # total share of each droplet = (valid samples) / S, times its weight
    assert w.sum() == pytest.approx(float((weight * valid_per_droplet / 10).sum()))
    assert np.isfinite(start).all() and np.isfinite(end).all()
    assert radius.shape == w.shape == (start.shape[0],)


def test_droplet_mode_and_sprite_checks(renderer, ctx, camera):
    renderer.set_droplet_sprite(disc_sprite(8, 1.0))
    batch = DropletBatch(
        np.zeros((1, 1, 3), np.float32) + [0, 0, 1], np.ones(1, np.float32) * 0.01, np.ones(1, np.float32)
    )
    with pytest.raises(SettingsError, match="droplet mode"):
        renderer.render_droplets(batch, "motion")
    with pytest.raises(SettingsError, match=r"\(s, s, 4\)"):
        renderer.set_droplet_sprite(np.ones((8, 6, 4)))
    with Renderer(camera, ctx) as fresh, pytest.raises(SettingsError, match="set_droplet_sprite"):
        fresh.render_droplets(batch)


def test_sprite_rows_run_down_the_image_and_columns_to_the_right(renderer, camera):
    sprite = disc_sprite(16, 0.0)
    sprite[:8, :, 0] = 1.0  # top half red
    sprite[8:, :, 2] = 1.0  # bottom half blue
    sprite[:, 8:, 1] = 1.0  # right half green
    renderer.set_droplet_sprite(sprite)
    z = 1.0
    r = 6.0 / camera.fx * z  # 6 px
    pos = np.array([[[0.0, 0.0, z]]], np.float32)
    layer = renderer.render_droplets(DropletBatch(pos, np.array([r], np.float32), np.ones(1, np.float32)))
    cx, cy = int(camera.cx), int(camera.cy)
    above, below = layer[cy - 4, cx - 1], layer[cy + 3, cx - 1]
    assert above[0] > 0.5 and above[2] == 0.0
    assert below[2] > 0.5 and below[0] == 0.0
    assert layer[cy - 1, cx + 3, 1] > 0.5 and layer[cy - 1, cx - 4, 1] == 0.0


def _subpixel_scene(camera, rng, n=1500, z=4.0):
    xy_px = rng.uniform(3, [camera.width - 3, camera.height - 3], (n, 2))
    pos = np.c_[(xy_px - [camera.cx, camera.cy]) / camera.fx * z, np.full(n, z)][None]
    radius = rng.uniform(0.007, 0.03, n)  # 0.1 .. 0.45 px at 4 m
    weight = rng.uniform(0.5, 1.0, n)
    return DropletBatch(
        np.repeat(pos, 3, axis=0).astype(np.float32), radius.astype(np.float32), weight.astype(np.float32)
    )


def test_merged_subpixel_droplets_keep_the_energy_and_the_picture(renderer, camera):
    """Point energies for sub-pixel splats: the sprites' total RGBA, the same image once blurred."""
    rng = np.random.default_rng(77)
    sprite = _textured_sprite(rng, 16)
    renderer.set_droplet_sprite(sprite)
    batch = _subpixel_scene(camera, rng)
    exact = renderer.render_droplets(batch).astype(np.float64)
    merged = renderer.render_droplets(batch, merge_subpixel=True).astype(np.float64)
    e_exact, e_merged = exact.sum((0, 1)), merged.sum((0, 1))
    assert e_exact[3] > 5.0
    np.testing.assert_allclose(e_merged, e_exact, rtol=0.02)
    assert np.any(np.abs(1.05 * e_merged / e_exact - 1.0) > 0.02)  # a 5 % error would show
    # enlarged sub-pixel discs sampled at pixel centres alias (each lights 0..4 centres), so the
    # two agree once blurred over a few pixels
    blur_exact = gaussian_filter(exact[..., 3], 3.0)
    blur_merged = gaussian_filter(merged[..., 3], 3.0)
    assert np.abs(blur_merged - blur_exact).max() < 0.12 * blur_exact.max()
    assert np.abs(blur_merged - blur_exact).mean() < 0.05 * blur_exact.mean()


def test_merged_subpixel_droplets_are_occluded_and_leave_big_ones_alone(renderer, camera):
    rng = np.random.default_rng(78)
    renderer.set_droplet_sprite(disc_sprite(16, 1.0))
    small = _subpixel_scene(camera, rng, n=400)
    depth = np.full((camera.height, camera.width), 3.0)  # in front of the droplets at 4 m ...
    depth[:, 32:] = np.nan  # ... on the left half only
    renderer.set_scene_depth(depth)
    alpha = renderer.render_droplets(small, merge_subpixel=True)[..., 3]
    assert alpha[:, :31].max() == 0.0 and alpha[:, 33:].sum() > 0.5
    renderer.set_scene_depth(np.full((camera.height, camera.width), np.inf))
    big = ballistic_droplets(rng, 20, 6, radius_m=(0.04, 0.06), speed_m_s=2.0)
    r_px = camera.fx * big.radius_m[None, :] / big.positions_cam_m[..., 2]
    assert np.nanmin(r_px) > 0.75  # every splat is drawn as a sprite in both modes
    np.testing.assert_array_equal(
        renderer.render_droplets(big, merge_subpixel=True), renderer.render_droplets(big)
    )


def _at_pixel(camera, col, row, z_m, r_px):
    """Camera-frame position [m] whose projection is the centre of pixel (col, row), and the
    radius [m] that projects to ``r_px`` there (square pixels: fx = fy)."""
    x = (col + 0.5 - camera.cx) * z_m / camera.fx
    y = (row + 0.5 - camera.cy) * z_m / camera.fy
    return np.array([x, y, z_m]), r_px * z_m / camera.fx


def test_split_splats_on_hand_placed_droplets(camera):
    """An analytic case. A sprite splat of weight w over a projected disc of radius r_px covers
    the square (2 r_px)^2 of the sprite texture, so a sub-pixel one carries the energy
    w (2 r_px)^2 into the pixel under its centre; each of the S sub-frame samples has w / S.
    Every droplet below is placed and sized by hand and its result written down from that."""
    from compositor.gl._prep import split_splats

    assert camera.fx == camera.fy
    n_sub = 4
    scene_z = np.full((camera.height, camera.width), 3.0e38, np.float32)
    scene_z[30:, :] = 2.0  # a wall at 2 m over the lower rows
    cases = [  # (col, row, z [m], r [px], weight, sub-frames present)
        (5, 5, 4.0, 0.3, 1.0, range(4)),  # 0: static, sub-pixel, all four samples
        (5, 5, 4.0, 0.2, 0.5, range(4)),  # 1: the same pixel: energies add
        (40, 10, 1.5, 0.1, 2.0, [0, 2]),  # 2: absent in two sub-frames: half its energy
        (20, 35, 3.0, 0.4, 1.0, range(4)),  # 3: behind the wall: nothing
        (21, 35, 1.0, 0.4, 1.0, range(4)),  # 4: in front of the wall: all of it
        (30, 20, 2.0, 3.0, 0.8, range(4)),  # 5: 3 px: four sprites of weight 0.2
        (10, 20, 0.03, 0.3, 1.0, range(4)),  # 6: in front of the near plane: dropped
        (0, 0, 4.0, 0.3, 1.0, range(4)),  # 7: moved outside the image below: nothing
    ]
    pos = np.full((n_sub, len(cases), 3), np.nan)
    radius, weight = np.zeros(len(cases)), np.zeros(len(cases))
    for i, (col, row, z, r_px, wt, present) in enumerate(cases):
        p, radius[i] = _at_pixel(camera, col, row, z, r_px)
        weight[i] = wt
        for s_ in present:
            pos[s_, i] = p
    pos[:, 7, 0] = -50.0  # far left of the frustum
    sprites, energy = split_splats(pos, radius, weight, camera.fx, camera.fy, camera.cx, camera.cy, scene_z)
    expected = np.zeros_like(energy, np.float64)
    expected[5, 5] = 1.0 * (2 * 0.3) ** 2 + 0.5 * (2 * 0.2) ** 2
    expected[10, 40] = 2.0 * (2 * 0.1) ** 2 * 2 / 4
    expected[35, 21] = 1.0 * (2 * 0.4) ** 2
    # radius and weight are stored as float32 (relative rounding ~6e-8 each, squared: ~2e-7)
    np.testing.assert_allclose(energy, expected, rtol=1e-6, atol=1e-12)
    assert sprites.shape == (4,)  # droplet 5 once per sub-frame, nothing else
    centre, _ = _at_pixel(camera, 30, 20, 2.0, 3.0)
    np.testing.assert_allclose(sprites["centre"], np.tile(centre, (4, 1)), rtol=1e-6)
    np.testing.assert_allclose(sprites["radius"], radius[5], rtol=1e-7)
    np.testing.assert_allclose(sprites["weight"], 0.8 / n_sub, rtol=1e-7)


def test_split_splats_keeps_every_splat_and_hides_only_what_is_behind(camera):
    """On a random scene: the sprites are the packed splats at least MIN_SPLAT_RADIUS_PX wide,
    in packing order, and the wall hides the sub-pixel energy on its side only."""
    from compositor.gl._prep import MIN_SPLAT_RADIUS_PX, pack_splats, split_splats

    rng = np.random.default_rng(79)
    small = _subpixel_scene(camera, rng, n=300)
    big = ballistic_droplets(rng, 20, 3, radius_m=(0.02, 0.06), speed_m_s=2.0)
    pos = np.concatenate([small.positions_cam_m, big.positions_cam_m], axis=1)
    pos[1, :40] = np.nan  # absent in one sub-frame
    pos[2, 40:50, 0] = np.nan  # a NaN in one coordinate only
    pos[0, 50:60, 0] += 3.0  # outside the image
    radius = np.concatenate([small.radius_m, big.radius_m])
    weight = np.concatenate([small.weight, big.weight])
    scene_z = np.full((camera.height, camera.width), 3.0e38, np.float32)
    scene_z[:, :20] = 3.5  # in front of the 4 m droplets on the left
    sprites, energy = split_splats(pos, radius, weight, camera.fx, camera.fy, camera.cx, camera.cy, scene_z)
    packed = pack_splats(pos, radius, weight)
    r_px = camera.fx * packed["radius"] / packed["centre"][:, 2]
    assert 0 < sprites.shape[0] < 100 and energy.sum() > 0.1
    np.testing.assert_array_equal(sprites, packed[r_px >= MIN_SPLAT_RADIUS_PX])
    # the wall hides the 4 m droplets on its side, not the nearer ones
    _, open_energy = split_splats(
        pos, radius, weight, camera.fx, camera.fy, camera.cx, camera.cy, np.full_like(scene_z, 3.0e38)
    )
    assert open_energy[:, :20].sum() > 2.0 * energy[:, :20].sum()
    np.testing.assert_array_equal(open_energy[:, 20:], energy[:, 20:])
