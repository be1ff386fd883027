"""Level of detail survives the alpha clamp (issue 15 §1): a thinned pass, whose kept drops and
droplets carry weights 1/p, has the mean alpha of the unthinned pass after compositing's
clamp, and no more saturated pixels.

Each scene is a field of identical drops (or splashes) and its thinned version is an exact
subset of it with weight N / M, so the two carry the same energy to the per-drop spread of
1/z^2 (a few 0.1 %): what differs after the clamp is what the clamp took. The weights are
those the pipeline's rules give where the clamp binds: a kept far drop drawn at the minimum
splat size adds w (r_px / 0.75)^2 ~ 1.5 of alpha to its pixels (as a 1.5e4-weighted streak at
40 m in 640x360 does), a kept far splash w x its droplets' energy to a few pixels.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from render_helpers import constant_textures, disc_sprite, streak_batch

from compositor.gl import DropletBatch, Renderer
from compositor.gl._programs import set_uniform
from compositor.scene.camera import Intrinsics

#: The issue's bars: mean alpha within 3 % of the unthinned render, at most 0.1 % of the
#: frame more saturated pixels.
ALPHA_RTOL = 0.03
SATURATED_EXCESS = 0.001
SATURATED_ALPHA = 0.999


@pytest.fixture(scope="module")
def wide_renderer(ctx, streak_raster):
    """96x54 (fx = 83 px), the shape of a video frame, and its own renderer."""
    r = Renderer(Intrinsics.from_fov(96, 54, 60.0), ctx, streak_raster=streak_raster)
    r.set_streak_textures(constant_textures([0.6, 0.7, 0.8]))
    r.set_droplet_sprite(disc_sprite(16, [0.9, 1.0, 1.1]))
    yield r
    r.release()


def _stats(layer):
    a = layer[..., 3].astype(np.float64)
    return a.mean(), np.mean(a >= SATURATED_ALPHA)


def _far_rain(k, rng, n, r_px=0.05):
    """n drops 28-32 m away falling 9 m/s for 1/48 s, images inside the frame; radius such
    that r_px = 0.05 at 30 m."""
    z = rng.uniform(28.0, 32.0, n)
    px = rng.uniform(0.1 * k.width, 0.9 * k.width, n)
    py = rng.uniform(0.1 * k.height, 0.85 * k.height, n)
    start = np.c_[(px - k.cx) * z / k.fx, (py - k.cy) * z / k.fy, z]
    end = start + [0.0, 9.0 / 48.0, 0.0]
    return start, end, r_px * 30.0 / k.fx


def _rain_pair(renderer, weight_error=1.0):
    k = renderer.intrinsics
    rng = np.random.default_rng(1506)
    n, m = 20_000, 60
    start, end, radius = _far_rain(k, rng, n)
    full = renderer.render_streaks(streak_batch(start, end, radius)).copy()
    w = weight_error * n / m  # 333: w (0.05 / 0.75)^2 = 1.5
    thin = renderer.render_streaks(streak_batch(start[:m], end[:m], radius, weight=w)).copy()
    return _stats(full), _stats(thin)


def test_thinned_far_rain_keeps_its_alpha_after_the_clamp(wide_renderer):
    (a_full, sat_full), (a_thin, sat_thin) = _rain_pair(wide_renderer)
    assert a_full > 0.02  # a visible veil, ~the sample street's far rain
    assert abs(a_thin / a_full - 1.0) < ALPHA_RTOL
    assert sat_thin <= sat_full + SATURATED_EXCESS


def test_the_rain_check_catches_the_unspread_rule_and_a_5_percent_error(wide_renderer):
    (a_full, _), (a_bad, _) = _rain_pair(wide_renderer, weight_error=0.95)
    assert abs(a_bad / a_full - 1.0) > ALPHA_RTOL
    prog = wide_renderer._capsule
    set_uniform(prog, "u_max_spread_alpha", 1.0e30)  # the rule before issue 15: no spreading
    try:
        from unittest import mock

        # ... (the CPU raster's copy of the rule too) and no copies (gl/_prep.streak_copies):
        # one place, the drop's own size
        with (
            mock.patch("compositor.gl._raster.MAX_SPREAD_ALPHA", 1.0e30),
            mock.patch("compositor.gl.streaks.streak_copies", lambda data, *args: data),
        ):
            (a_full, sat_full), (a_old, sat_old) = _rain_pair(wide_renderer)
    finally:
        from compositor.gl._prep import MAX_SPREAD_ALPHA

        set_uniform(prog, "u_max_spread_alpha", MAX_SPREAD_ALPHA)
    assert a_old / a_full - 1.0 < -ALPHA_RTOL
    assert sat_old > sat_full + SATURATED_EXCESS


def _splashes(k, rng, n_splash, n_droplet=40, z_m=8.0, n_sub=8, exposure_s=1 / 48):
    """n_splash splashes on a wall 8 m away, each n_droplet droplets of radius 2 mm
    (0.02 px) leaving its impact point at 0.5-1.5 m/s in the wall's plane, sampled at the S
    slot centres; impact points inside the frame."""
    px = rng.uniform(0.15 * k.width, 0.85 * k.width, n_splash)
    py = rng.uniform(0.15 * k.height, 0.85 * k.height, n_splash)
    origin = np.c_[(px - k.cx) * z_m / k.fx, (py - k.cy) * z_m / k.fy, np.full(n_splash, z_m)]
    angle = rng.uniform(0, 2 * np.pi, (n_splash, n_droplet))
    speed = rng.uniform(0.5, 1.5, (n_splash, n_droplet))
    v = np.stack([speed * np.cos(angle), speed * np.sin(angle), np.zeros_like(speed)], -1)
    t = (np.arange(n_sub) + 0.5) / n_sub * exposure_s
    pos = origin[None, :, None, :] + t[:, None, None, None] * v[None]
    return pos.reshape(n_sub, -1, 3).astype(np.float32), z_m


def _splash_pair(renderer, weight_error=1.0, spread=True):
    k = renderer.intrinsics
    rng = np.random.default_rng(2007)
    n, m, n_droplet = 1000, 4, 40
    pos, z_m = _splashes(k, rng, n, n_droplet)
    renderer.set_scene_depth(np.full((k.height, k.width), z_m + 0.05))
    radius = np.full(pos.shape[1], 0.002, np.float32)

    splash = np.repeat(np.arange(n), n_droplet)

    def render(p, w):
        m_drop = p.shape[1]
        batch = DropletBatch(p, radius[:m_drop], np.full(m_drop, w, np.float32), splash[:m_drop])
        if spread:
            return renderer.render_droplets(batch, "analytic", merge_subpixel=True).copy()
        from unittest import mock

        from compositor.gl import _paths

        original = _paths.deposit_paths

        def unspread(*args, **kwargs):
            return original(*args, **{**kwargs, "copy_weight": np.inf})

        with mock.patch("compositor.gl._paths.deposit_paths", unspread):
            return renderer.render_droplets(batch, "analytic", merge_subpixel=True).copy()

    full = render(pos, 1.0)
    thin = render(pos[:, : m * n_droplet], weight_error * n / m)  # w = 250
    return _stats(full), _stats(thin)


def test_thinned_far_splashes_keep_their_alpha_after_the_clamp(wide_renderer):
    (a_full, sat_full), (a_thin, sat_thin) = _splash_pair(wide_renderer)
    assert a_full > 0.005  # ~ the sample street's splash pass (0.014)
    assert abs(a_thin / a_full - 1.0) < ALPHA_RTOL
    assert sat_thin <= sat_full + SATURATED_EXCESS


def test_the_splash_check_catches_the_unspread_rule_and_a_5_percent_error(wide_renderer):
    (a_full, _), (a_bad, _) = _splash_pair(wide_renderer, weight_error=0.95)
    assert abs(a_bad / a_full - 1.0) > ALPHA_RTOL
    (a_full, sat_full), (a_old, sat_old) = _splash_pair(wide_renderer, spread=False)
    assert a_old / a_full - 1.0 < -ALPHA_RTOL
    assert sat_old > sat_full + SATURATED_EXCESS


def _heavy_far_drop(renderer, copies=True):
    """One far drop of weight 333 at 30 m, r_px = 0.05 (peak alpha 1.5 at the minimum size, as
    on the sample street): (its layer, its analytic energy w pi r_px^2)."""
    from unittest import mock

    k = renderer.intrinsics
    renderer.set_scene_depth(np.full((k.height, k.width), np.inf))
    radius = 0.05 * 30.0 / k.fx
    start = np.array([[0.0, -0.3, 30.0]])  # near the image centre
    end = start + [0.0, 9.0 / 48.0, 0.0]
    patch = mock.patch("compositor.gl.streaks.streak_copies", lambda data, *args: data)
    with patch if not copies else contextlib.nullcontext():
        heavy = renderer.render_streaks(streak_batch(start, end, radius, weight=333.0)).copy()
    return heavy, 333.0 * np.pi * 0.05**2


def _widest_blob_px(alpha, lit=1e-3):
    """Width [px] across the fall (image x) of the widest 8-connected blob of alpha > lit."""
    from scipy import ndimage

    labels, n = ndimage.label(alpha > lit, structure=np.ones((3, 3)))
    return max(int(np.ptp(np.nonzero(labels == i)[1])) + 1 for i in range(1, n + 1))


def test_a_heavy_far_drop_is_drawn_as_thin_streaks_with_its_energy(wide_renderer):
    """Issue 15: a thinned far drop is several thin streaks (copies at their own places), not a
    soft disc: every lit blob at most 3 px wide (a streak drawn at the minimum radius 0.75 px
    lights 2-3 columns), peak alpha near MAX_SPREAD_ALPHA (copies seldom overlap), and the
    energy w pi r_px^2 within 3 % (no occlusion, the copies inside the frame; a sub-pixel disc
    sampled at pixel centres has its energy only on average over its sub-pixel position, and
    12 copies leave a ~1-2 % spread)."""
    from compositor.gl._prep import MAX_SPREAD_ALPHA

    heavy, one = _heavy_far_drop(wide_renderer)
    a = heavy[..., 3].astype(np.float64)
    assert a.sum() == pytest.approx(one, rel=0.03)
    assert _widest_blob_px(a) <= 3
    assert a.max() <= 2.0 * MAX_SPREAD_ALPHA


def test_the_thin_streak_check_catches_the_widened_disc(wide_renderer):
    """The rule before: one disc widened to peak MAX_SPREAD_ALPHA, ~5 px across (radius 0.75 x
    sqrt(1.5 / 0.125) = 2.6 px): the same energy, but the width check fails."""
    heavy, one = _heavy_far_drop(wide_renderer, copies=False)
    a = heavy[..., 3].astype(np.float64)
    assert a.sum() == pytest.approx(one, rel=0.03)
    assert _widest_blob_px(a) >= 5


@pytest.fixture(scope="module")
def hd_renderer(ctx, streak_raster):
    """192x108 (fx = 166 px): droplets twice as wide on screen as in ``wide_renderer``."""
    r = Renderer(Intrinsics.from_fov(192, 108, 60.0), ctx, streak_raster=streak_raster)
    r.set_streak_textures(constant_textures([0.6, 0.7, 0.8]))
    r.set_droplet_sprite(disc_sprite(16, [0.9, 1.0, 1.1]))
    yield r
    r.release()


def _heavy_splash_pair(renderer, weight_error=1.0, parts=32):
    """4000 splashes of 40 droplets (r_px 0.04) against 4 of them with weight 1000: the weights
    of 1080p at 100 mm/h, where one thinned droplet alone puts several units of alpha on its
    few pixels. ``parts``: MAX_DROPLET_PARTS (1: each droplet drawn whole, at one copy)."""
    from unittest import mock

    from compositor.gl import _paths

    k = renderer.intrinsics
    n, m, n_droplet = 4000, 4, 40
    pos, z_m = _splashes(k, np.random.default_rng(2007), n, n_droplet)
    renderer.set_scene_depth(np.full((k.height, k.width), z_m + 0.05))
    radius = np.full(pos.shape[1], 0.002, np.float32)
    splash = np.repeat(np.arange(n), n_droplet)

    def render(p, w):
        md = p.shape[1]
        batch = DropletBatch(p, radius[:md], np.full(md, w, np.float32), splash[:md])
        with mock.patch.object(_paths, "MAX_DROPLET_PARTS", parts):
            return renderer.render_droplets(batch, "analytic", merge_subpixel=True).copy()

    full = render(pos, 1.0)
    thin = render(pos[:, : m * n_droplet], weight_error * n / m)
    return _stats(full), _stats(thin)


def test_heavily_thinned_splashes_keep_their_alpha_after_the_clamp(hd_renderer):
    """Weight 1000: the droplets drawn in parts at their own copy positions keep the alpha of
    the 4000 splashes within 3 % (measured 0.984), with no more saturated pixels (+0.1 %)."""
    (a_full, sat_full), (a_thin, sat_thin) = _heavy_splash_pair(hd_renderer)
    assert a_full > 0.02
    assert abs(a_thin / a_full - 1.0) < ALPHA_RTOL
    assert sat_thin <= sat_full + SATURATED_EXCESS


def test_the_heavy_splash_check_catches_whole_droplets_and_a_5_percent_error(hd_renderer):
    """The same check fails for a 5 % weight error, and for droplets drawn whole (one copy
    each: the rule before, measured 0.51 of the alpha and 1.5 % of the frame saturated)."""
    (a_full, _), (a_bad, _) = _heavy_splash_pair(hd_renderer, weight_error=0.95)
    assert abs(a_bad / a_full - 1.0) > ALPHA_RTOL
    (a_full, sat_full), (a_old, sat_old) = _heavy_splash_pair(hd_renderer, parts=1)
    assert a_old / a_full - 1.0 < -ALPHA_RTOL
    assert sat_old > sat_full + SATURATED_EXCESS


def test_streak_copies_match_the_numpy_reference(wide_renderer):
    """Far drops of weight 333 near the frame's border (copies reflected into it): the GL pass
    equals ``reference.streaks_numpy`` (the render tests' tolerance), and keeps w pi r_px^2."""
    from render_helpers import assert_pass_close

    from compositor.gl.reference import streaks_numpy

    k = wide_renderer.intrinsics
    wide_renderer.set_scene_depth(np.full((k.height, k.width), np.inf))
    z, r_px = 30.0, 0.05
    px = np.array([2.0, 48.0, 93.0, 10.0])
    py = np.array([3.0, 50.0, 27.0, 20.0])
    start = np.c_[(px - k.cx) * z / k.fx, (py - k.cy) * z / k.fy, np.full(4, z)]
    end = start + [0.0, 9.0 / 48.0, 0.0]
    batch = streak_batch(start, end, r_px * z / k.fx, weight=333.0)
    gl = wide_renderer.render_streaks(batch).astype(np.float64)
    ref = streaks_numpy(batch, k, None, constant_textures([0.6, 0.7, 0.8]))
    assert_pass_close("streaks", gl, ref)
    # 4 x 333 pi r_px^2, within 3 % (sub-pixel discs sampled at pixel centres; 48 copies)
    assert gl[..., 3].sum() == pytest.approx(4 * 333.0 * np.pi * r_px**2, rel=0.03)
