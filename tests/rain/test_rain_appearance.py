"""The ray-traced oscillating-drop streak database."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compositor.errors import RainifyWarning, SettingsError
from compositor.optics.envmap import EnvironmentMap
from compositor.rain.appearance import build_streak_appearance

UP = np.array([0.0, -1.0, 0.0])
FALL = -UP
SMALL = dict(elevations_deg=(0.0, 40.0), n_phases=4, width=8, length=24, rays_along=12)


def _white(h: int = 16) -> EnvironmentMap:
    return EnvironmentMap(np.ones((h, 2 * h, 3), np.float32), UP)


def _patchy(h: int = 32) -> EnvironmentMap:
    lat = np.full((h, 2 * h, 3), 0.05, np.float32)
    lat[4:8, 20:26] = 20.0  # a small bright light above and to the left
    lat[: h // 2, :, 2] += 0.5  # a bluish sky
    return EnvironmentMap(lat, UP)


def test_layout_and_types():
    app = build_streak_appearance(_white(), FALL, 1 / 60, **SMALL)
    assert app.textures.shape == (8, 24, 8, 3) and app.textures.dtype == np.float32
    assert app.coverage.shape == (8, 24, 8)
    assert app.n_phases == 4 and app.elevations_deg.tolist() == [0.0, 40.0]
    # the (2, 0) period of a 1.6 mm drop: 2 pi / sqrt(8 sigma / (rho a^3))
    assert app.oscillation_period_s == pytest.approx(2 * math.pi / math.sqrt(8 * 0.0728 / (1000 * 0.8e-3**3)))


def test_white_environment_gives_white_streaks_covering_pi_over_4():
    """A lossless drop under a uniform environment has the environment's radiance, and its
    silhouette's chord averages pi/4 of the diameter across the streak (a near-sphere)."""
    app = build_streak_appearance(_white(), FALL, 1 / 60, **SMALL)
    covered = app.coverage > 0
    np.testing.assert_allclose(app.textures[covered], 1.0, rtol=1e-5)
    # an oscillating, slightly oblate drop: its silhouette stays within a few % of a disc's
    assert app.coverage.mean() == pytest.approx(math.pi / 4, rel=0.05)
    # centre columns are covered by (nearly) the full diameter, edge columns much less
    assert app.coverage[..., 3:5].mean() > 0.9 and app.coverage[..., [0, -1]].mean() < 0.5
    # a small still drop is a sphere (b/a = 0.999 at 0.5 mm): chords average pi/4 in every row
    sphere = build_streak_appearance(
        _white(), FALL, 1 / 60, diameter_mm=0.5, a20=0.0, a31=0.0, **{**SMALL, "rays_along": 64}
    )
    np.testing.assert_allclose(sphere.coverage.mean(axis=2), math.pi / 4, rtol=0.015)
    np.testing.assert_allclose(sphere.textures[sphere.coverage > 0], 1.0, rtol=1e-5)


def test_oscillation_modulates_the_streak_along_its_length():
    env = _patchy()
    still = build_streak_appearance(env, FALL, 1 / 60, a20=0.0, a31=0.0, **SMALL)
    moving = build_streak_appearance(env, FALL, 1 / 60, **SMALL)
    np.testing.assert_allclose(still.textures.std(axis=1), 0.0, atol=1e-5)
    assert moving.textures.std(axis=1).mean() > 0.005
    # the phases of one elevation are different streaks
    assert np.abs(moving.textures[0] - moving.textures[2]).mean() > 1e-3


def test_lighting_follows_the_environment_map():
    dim = _patchy()
    bright = EnvironmentMap(dim.latlong * 3.0, UP)
    a = build_streak_appearance(dim, FALL, 1 / 60, **SMALL)
    b = build_streak_appearance(bright, FALL, 1 / 60, **SMALL)
    np.testing.assert_allclose(b.textures, 3.0 * a.textures, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(a.coverage, b.coverage)


def test_layer_for_picks_the_nearest_elevation_and_the_phase():
    app = build_streak_appearance(_white(), FALL, 1 / 60, **SMALL)
    e = np.radians([0.0, 15.0, 35.0, 80.0, -30.0])
    dirs = np.column_stack([np.zeros(5), np.sin(e), np.cos(e)])  # +y = down = along the fall
    np.testing.assert_allclose(app.view_elevation_deg(dirs), np.degrees(e), atol=1e-9)
    layers = app.layer_for(dirs, np.array([0, 1, 2, 7, 3]))
    assert layers.dtype == np.int32
    assert layers.tolist() == [0, 1, 4 + 2, 4 + 3, 3]


def test_cache_round_trip_and_invalidation(tmp_path):
    env = _patchy()
    a = build_streak_appearance(env, FALL, 1 / 60, cache_dir=tmp_path, **SMALL)
    files = list(tmp_path.glob("streaks-*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob(".streaks-*"))
    b = build_streak_appearance(env, FALL, 1 / 60, cache_dir=tmp_path, **SMALL)
    np.testing.assert_array_equal(a.textures, b.textures)
    assert b.oscillation_period_s == a.oscillation_period_s
    # another exposure or another envmap is another entry
    build_streak_appearance(env, FALL, 1 / 30, cache_dir=tmp_path, **SMALL)
    build_streak_appearance(_white(32), FALL, 1 / 60, cache_dir=tmp_path, **SMALL)
    assert len(list(tmp_path.glob("streaks-*.npz"))) == 3
    # a damaged entry is rebuilt, not trusted
    files[0].write_bytes(b"not an npz")
    c = build_streak_appearance(env, FALL, 1 / 60, cache_dir=tmp_path, **SMALL)
    np.testing.assert_array_equal(a.textures, c.textures)


def test_a_cache_folder_that_cannot_be_made_costs_a_warning_not_the_render(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.warns(RainifyWarning, match="cannot keep the streak database in the cache"):
        app = build_streak_appearance(_white(), FALL, 1 / 60, cache_dir=blocker / "rainify", **SMALL)
    reference = build_streak_appearance(_white(), FALL, 1 / 60, **SMALL)
    np.testing.assert_array_equal(app.textures, reference.textures)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(exposure_s=0.0), "exposure"),
        (dict(fall_dir_cam=(0, 0, 0)), "fall direction"),
        (dict(elevations_deg=(0.0, 95.0)), "elevations"),
        (dict(n_phases=0), "n_phases"),
    ],
)
def test_bad_settings_raise(kwargs, match):
    args = dict(envmap=_white(), fall_dir_cam=FALL, exposure_s=1 / 60, **SMALL)
    args.update(kwargs)
    with pytest.raises(SettingsError, match=match):
        build_streak_appearance(**args)


def test_the_nearest_index_is_argmins_including_ties_and_the_ends():
    from compositor.rain.appearance import nearest_index

    rng = np.random.default_rng(5)
    grid = np.array([-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0])
    values = np.concatenate(
        [
            rng.uniform(-100.0, 100.0, 10_000),
            grid,  # on the grid
            0.5 * (grid[1:] + grid[:-1]),  # halfway: argmin takes the lower
            [-1e9, 1e9],
        ]
    )
    expected = np.argmin(np.abs(values[:, None] - grid[None, :]), axis=1)
    np.testing.assert_array_equal(nearest_index(values, grid), expected)
    # an unsorted grid and non-finite values take argmin's own answer
    shuffled = grid[[3, 0, 6, 1, 5, 2, 4]]
    np.testing.assert_array_equal(
        nearest_index(values, shuffled), np.argmin(np.abs(values[:, None] - shuffled[None, :]), axis=1)
    )
    with_nan = np.array([np.nan, 10.0])
    np.testing.assert_array_equal(nearest_index(with_nan, grid), [0, 3])
    # companion: the "nearest" that takes the upper entry on ties differs from argmin
    hi = np.minimum(np.searchsorted(grid, values), grid.size - 1)
    lo = np.maximum(hi - 1, 0)
    upper = np.where(np.abs(values - grid[hi]) <= np.abs(values - grid[lo]), hi, lo)
    assert np.any(upper != expected)
