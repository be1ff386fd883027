"""Continuous motion blur of droplets (issue 15 §5): capsules and sub-pixel energy along the path."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import assert_pass_close, ballistic_droplets, disc_sprite

from compositor.gl import DropletBatch
from compositor.gl._paths import deposit_paths, deposit_paths_numpy
from compositor.gl._prep import split_splats
from compositor.gl.reference import segments_numpy
from compositor.gl.renderer import sprite_mean_radiance


def _moving_subpixel(camera, x0_px, x1_px, y0_px, y1_px, z_m=4.0, radius_m=0.003, n_sub=8):
    """One sub-pixel droplet moving at constant depth from (x0, y0) to (x1, y1) [px] over the
    exposure, sampled at the S slot centres (as the simulator samples it)."""
    t = (np.arange(n_sub) + 0.5) / n_sub
    x = x0_px + t * (x1_px - x0_px)
    y = y0_px + t * (y1_px - y0_px)
    pos = np.stack(
        [(x - camera.cx) * z_m / camera.fx, (y - camera.cy) * z_m / camera.fy, np.full(n_sub, z_m)], 1
    )
    return DropletBatch(
        pos[:, None, :].astype(np.float32), np.array([radius_m], np.float32), np.ones(1, np.float32)
    )


def _profile_along(energy, x0, x1, y0, y1, margin_px=2.0, bin_px=2.0, half_width_px=2.5):
    """The trail's intensity profile: the energy of the pixels whose centres lie within
    ``half_width_px`` of the path, summed in bins of ``bin_px`` along it (its linear density,
    independent of where the path crosses the pixel grid), over the path's interior
    (``margin_px`` from each end, where it fades in and out)."""
    length = np.hypot(x1 - x0, y1 - y0)
    d = np.array([x1 - x0, y1 - y0]) / length
    rows, cols = np.mgrid[0 : energy.shape[0], 0 : energy.shape[1]]
    qx, qy = cols + 0.5 - x0, rows + 0.5 - y0
    along = qx * d[0] + qy * d[1]
    across = np.abs(-qx * d[1] + qy * d[0])
    edges = np.arange(margin_px, length - margin_px - bin_px + 1e-9, bin_px)
    near = across <= half_width_px
    return np.array([energy[near & (along >= e) & (along < e + bin_px)].sum() for e in edges])


def _scene_z(camera, value=np.inf):
    return np.full((camera.height, camera.width), value)


@pytest.mark.parametrize("slope", [0.0, 0.37, 1.0, 2.3])
def test_a_fast_subpixel_droplet_leaves_a_gapless_trail_with_the_samples_energy(camera, slope):
    """>= 40 px in one exposure: the trail's interior has min/max > 0.5 (the issue's bar), and
    its energy is that of today's 8 sub-frame samples within 2 % (equal here to float32
    rounding: constant depth, every piece inside the image)."""
    x0, y0 = 8.3, 6.2
    dx = 44.0 / np.hypot(1.0, slope)
    x1, y1 = x0 + dx, y0 + slope * dx
    batch = _moving_subpixel(camera, x0, x1, y0, y1)
    k = camera
    segs, energy = deposit_paths(
        batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, _scene_z(k)
    )
    assert segs[0].shape[0] == 0  # all sub-pixel
    _, dots = split_splats(
        batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, _scene_z(k)
    )
    np.testing.assert_allclose(energy.sum(dtype=np.float64), dots.sum(dtype=np.float64), rtol=0.02)
    prof = _profile_along(energy, x0, x1, y0, y1)
    assert prof.min() / prof.max() > 0.5
    # the companion: today's sub-frame dots fail the same test (gaps of 44/8 = 5.5 px)
    dotted = _profile_along(dots, x0, x1, y0, y1)
    assert dotted.min() / dotted.max() < 0.5


def test_the_gap_check_catches_a_trail_with_missing_pieces(camera):
    """A path deposited with pieces 4 px apart (an 8x too coarse step) is dotted and fails."""
    x0, y0, x1, y1 = 6.4, 20.1, 56.9, 31.7
    batch = _moving_subpixel(camera, x0, x1, y0, y1)
    k = camera
    _, coarse = deposit_paths(
        batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, _scene_z(k), step_px=4.0
    )
    assert _profile_along(coarse, x0, x1, y0, y1).min() / _profile_along(coarse, x0, x1, y0, y1).max() < 0.5


def test_the_energy_check_catches_a_5_percent_error(camera):
    batch = _moving_subpixel(camera, 5.0, 55.0, 10.0, 40.0)
    k = camera
    _, dots = split_splats(
        batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, _scene_z(k)
    )
    heavier = DropletBatch(batch.positions_cam_m, batch.radius_m, batch.weight * 1.05)
    _, energy = deposit_paths(
        heavier.positions_cam_m, heavier.radius_m, heavier.weight, k.fx, k.fy, k.cx, k.cy, _scene_z(k)
    )
    assert abs(energy.sum(dtype=np.float64) / dots.sum(dtype=np.float64) - 1.0) > 0.02


def test_numba_kernel_matches_the_numpy_reference(camera):
    """Gappy, near-clipped, occluded and mixed-size droplets: the same capsules and energies
    (float64 in both, float32 out; summation order differs: rtol 1e-5)."""
    rng = np.random.default_rng(15)
    batch = ballistic_droplets(rng, 300, 8, radius_m=(0.0005, 0.03), speed_m_s=4.0)
    pos = batch.positions_cam_m.copy()
    pos[:3, ::5] = np.nan
    pos[5:, 1::7] = np.nan
    pos[::2, 3::11] = np.nan
    pos[:, 0, 2] = np.linspace(0.02, 0.2, pos.shape[0])  # crosses the near plane
    scene_z = _scene_z(camera, 2.0)
    scene_z[:, :20] = np.inf
    k = camera
    args = (pos, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, scene_z)
    (s1, e1, r1, w1), en1 = deposit_paths(*args)
    (s2, e2, r2, w2), en2 = deposit_paths_numpy(*args)
    assert en2.sum() > 1.0 and s2.shape[0] > 10
    np.testing.assert_allclose(en1, en2, rtol=1e-5, atol=1e-7)

    def rows(s, e, r, w):
        a = np.c_[s, e, r, w]
        return a[np.lexsort(a.T[::-1])]

    # the compiled kernel may fuse p - 0.5 (q - p) into one multiply-add: 1e-7 relative
    np.testing.assert_allclose(rows(s1, e1, r1, w1), rows(s2, e2, r2, w2), rtol=1e-7, atol=1e-9)


def test_droplets_with_more_pieces_than_the_first_buffer(camera):
    """The walk starts with room for 1024 pieces and never replaces that buffer inside its
    segment loop: a droplet asking for more is counted, given a bigger buffer and walked again
    from its first segment, its capsule rows dropped and written again. Paths of 1,300-3,300
    px (2,600-6,600 pieces at 0.5 px), sub-pixel or starting as capsules near the camera, in
    place and thinned: the reference's capsules and energies (its tolerances, above)."""
    n_sub = 8
    t = np.linspace(0.0, 1.0, n_sub)
    pos = np.full((n_sub, 6, 3), np.nan)
    for j, (x_span, z0, z1) in enumerate([(60.0, 2.0, 2.0), (40.0, 1.5, 3.0), (60.0, 2.0, 2.0)] * 2):
        pos[:, j, 0] = -x_span / 2 + x_span * t
        pos[:, j, 1] = 0.05 * j
        pos[:, j, 2] = z0 + (z1 - z0) * t
    pos[:2, 2::3, 2] = [[0.3], [0.6]]  # the third: capsules near the camera, then 2,400 pieces
    pos[3, 1] = np.nan  # a gap: two runs, with their half-slot extensions
    radius = np.array([1e-4, 1e-4, 0.02, 1e-4, 1e-4, 0.02])  # the last of each three: capsules near
    weight = np.array([1.0, 1.0, 1.0, 40.0, 40.0, 40.0])  # the second three thinned, in parts
    k = camera
    path_px = k.fx * np.abs(np.diff(pos[..., 0] / pos[..., 2], axis=0)).sum(0)
    assert np.nanmin(path_px) / 0.5 > 2 * 1024  # every droplet overflows 1024 pieces
    scene_z = _scene_z(camera, 50.0)
    for j in range(pos.shape[1]):  # one droplet a call: each overflows a fresh first buffer
        args = (pos[:, j : j + 1], radius[j : j + 1], weight[j : j + 1], k.fx, k.fy, k.cx, k.cy, scene_z)
        (s1, e1, r1, w1), en1 = deposit_paths(*args)
        (s2, e2, r2, w2), en2 = deposit_paths_numpy(*args)
        assert en2.sum() > 0, j  # energy in view
        assert (s2.shape[0] > 0) == (j % 3 == 2), j  # the near ones start as capsules
        np.testing.assert_allclose(en1, en2, rtol=1e-5, atol=1e-7)
        assert s1.shape == s2.shape  # no capsule row written twice

        def rows(s, e, r, w):  # the two list a droplet's segments in different orders
            a = np.c_[s, e, r, w]
            return a[np.lexsort(a.T[::-1])]

        np.testing.assert_allclose(rows(s1, e1, r1, w1), rows(s2, e2, r2, w2), rtol=1e-7, atol=1e-9)


def test_occluded_pixels_get_no_path_energy(camera):
    batch = _moving_subpixel(camera, 4.0, 60.0, 24.0, 24.0, z_m=4.0)
    scene_z = _scene_z(camera)
    scene_z[:, 30:40] = 3.0  # a pole in front of the droplet
    k = camera
    _, energy = deposit_paths(
        batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, scene_z
    )
    assert energy[:, 30:40].sum() == 0.0
    assert energy[:, 10:28].sum() > 0 and energy[:, 42:58].sum() > 0


def test_continuous_pass_matches_capsules_plus_deposit_reference(renderer, camera):
    """render_droplets("analytic", merge_subpixel=True) = the analytic numpy reference of the
    capsules + the deposited energy x the sprite's mean, alpha clamped."""
    rng = np.random.default_rng(70)
    sprite = disc_sprite(12, [1.1, 0.8, 0.5])
    batch = ballistic_droplets(rng, 120, 8, radius_m=(0.001, 0.03), speed_m_s=3.0)
    depth = np.full((camera.height, camera.width), 2.5)
    depth[:, :12] = np.inf
    renderer.set_droplet_sprite(sprite)
    renderer.set_scene_depth(depth)
    gl = renderer.render_droplets(batch, "analytic", merge_subpixel=True)
    k = camera
    (s, e, r, w), energy = deposit_paths_numpy(
        batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, depth
    )
    assert energy.sum() > 0.1 and s.shape[0] > 5
    ref = segments_numpy(s, e, r, w, camera, depth, sprite_mean_radiance(sprite))
    ref += energy[..., None] * renderer._sprite_mean_rgba[None, None, :]
    a = ref[..., 3:4]
    ref = np.where(a > 1, ref / np.where(a > 1, a, 1), ref)
    assert_pass_close("droplets", gl, ref)


def test_continuous_and_subframe_passes_carry_the_same_energy(renderer, camera):
    """Mixed sizes, moving in depth: total premultiplied RGBA within 2 % of the sprite pass."""
    rng = np.random.default_rng(8)
    renderer.set_droplet_sprite(disc_sprite(16, [1.2, 0.9, 0.6]))
    b = ballistic_droplets(rng, 200, 8, radius_m=(0.0008, 0.012), speed_m_s=2.5)
    batch = DropletBatch(b.positions_cam_m, b.radius_m, b.weight * np.float32(0.3))
    sub = renderer.render_droplets(batch, "subframes", merge_subpixel=True).astype(np.float64)
    cont = renderer.render_droplets(batch, "analytic", merge_subpixel=True).astype(np.float64)
    assert sub[..., 3].max() < 1.0  # no clamp: the sums compare energies
    np.testing.assert_allclose(cont.sum((0, 1)), sub.sum((0, 1)), rtol=0.02)


def test_numba_kernel_matches_the_numpy_reference_for_thinned_splashes(camera):
    """Splashes of weight 20..300 (3..38 copies over discs of 2.5..10 px radius: 1 px^2 per
    weight, so that the 64x48 frame holds them) on a surface with sky above and a pole in
    front: the energies agree (rtol 1e-5, as above); the copies add nothing to the sky or the
    pole that the splashes drawn in place do not."""
    rng = np.random.default_rng(151)
    b = ballistic_droplets(rng, 60, 8, radius_m=(0.0005, 0.002), speed_m_s=2.0)
    splash = np.repeat(np.arange(12), 5)  # 12 splashes of 5 droplets
    weight = rng.uniform(20.0, 300.0, 12)[splash].astype(np.float32)
    scene_z = np.full((camera.height, camera.width), 3.0)
    scene_z[:, 40:] = 0.5  # a pole in front of every droplet
    scene_z[:8] = np.inf  # sky
    k = camera
    args = (b.positions_cam_m, b.radius_m, weight, k.fx, k.fy, k.cx, k.cy, scene_z)
    _, en1 = deposit_paths(*args, splash_id=splash, spread_area_px2=1.0)
    _, en2 = deposit_paths_numpy(*args, splash_id=splash, spread_area_px2=1.0)
    _, in_place = deposit_paths(*args, splash_id=splash, copy_weight=np.inf)
    assert en2.sum() > 0.5
    # the copies moved the energy of the droplets 2-2.5 m away (the 3 m surface is within
    # SPREAD_DEPTH_RATIO of them only), the nearer ones stay in place
    assert np.abs(en2 - in_place).sum() > 0.2 * in_place.sum()
    np.testing.assert_allclose(en1, en2, rtol=1e-5, atol=1e-7)
    assert en1[:8].sum() <= in_place[:8].sum() * (1 + 1e-5) + 1e-7
    assert en1[8:, 40:].sum() == 0.0


def test_a_thinned_droplet_keeps_its_scatter_from_frame_to_frame(camera):
    """A thinned droplet is scattered by a hash of its key (its splash and its number there,
    ``DropletBatch.scatter_keys``), not of its index in the batch: in the next frame's batch,
    where other droplets come before it, its energy lands on the same pixels. Companion: keyed
    by the batch index (no splash ids), the same droplet lands elsewhere (a flicker)."""
    k = camera
    scene_z = np.full((k.height, k.width), 3.0)
    # droplet X: static, 3 m away at the image centre, weight 60 (scattered over ~30 px^2 x 60)
    x = np.array([[[0.0, 0.0, 2.9]]] * 8, np.float32)
    # droplet Y: far off in the left edge, a different splash, drawn before X in frame 2
    y = np.array([[[-2.9 * k.cx / k.fx * 0.95, 0.0, 2.9]]] * 8, np.float32)
    r, w = np.float32(0.0006), np.float32(60.0)

    def energy(batch):
        _, e = deposit_paths(
            batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, scene_z,
            splash_id=batch.scatter_keys(),
        )  # fmt: skip
        return e

    frame1 = DropletBatch(x, np.array([r]), np.array([w]), np.array([7 << 32 | 3]), np.array([11]))
    frame2 = DropletBatch(
        np.concatenate([y, x], axis=1), np.array([r, r]), np.array([w, w]),
        np.array([8 << 32 | 0, 7 << 32 | 3]), np.array([2, 11]),
    )  # fmt: skip
    e1, e2 = energy(frame1), energy(frame2)
    right = np.s_[:, k.width // 4 :]  # X's scatter; Y's stays within a quarter of the width
    assert e1.sum() > 0 and e1[right].sum() == pytest.approx(e1.sum(), rel=1e-6)
    assert e2[:, : k.width // 4].sum() > 0  # Y is drawn
    np.testing.assert_array_equal(e2[right], e1[right])
    by_index = [DropletBatch(b.positions_cam_m, b.radius_m, b.weight) for b in (frame1, frame2)]
    assert not np.array_equal(energy(by_index[1])[right], energy(by_index[0])[right])
