"""Rain fog beyond the drawn field: the continuum limit of the drops' coverage."""

from __future__ import annotations

import numpy as np
import pytest

from compositor.errors import SettingsError
from compositor.optics.envmap import EnvironmentMap
from compositor.rain import drops
from compositor.rain.appearance import build_streak_appearance
from compositor.rain.fog import fog_radiance, rain_extinction_per_m, rain_fog_transmittance


def test_extinction_is_the_coverage_rate_of_the_drops():
    assert rain_extinction_per_m(25.0) * 7.0 == pytest.approx(drops.rain_optical_depth(25.0, 7.0))
    assert rain_extinction_per_m(50.0) > rain_extinction_per_m(10.0)


def test_transmittance_is_beer_lambert_behind_far():
    far = 30.0
    z = np.array([5.0, 30.0, 31.0, 130.0])
    t = rain_fog_transmittance(z, 25.0, far)
    beta = rain_extinction_per_m(25.0)
    np.testing.assert_allclose(t, [1.0, 1.0, np.exp(-beta), np.exp(-100 * beta)], rtol=1e-12)
    # a thin layer removes what the drops would cover in it
    assert 1.0 - t[2] == pytest.approx(drops.rain_optical_depth(25.0, 1.0), rel=1e-3)


def test_holes_in_depth_are_sky():
    z = np.array([np.nan, np.inf, -1.0, 0.0, 5000.0])
    t = rain_fog_transmittance(z, 25.0, 30.0, sky_depth_m=800.0)
    np.testing.assert_allclose(t, np.exp(-rain_extinction_per_m(25.0) * 770.0), rtol=1e-12)


def test_bad_fog_settings_raise():
    with pytest.raises(SettingsError):
        rain_fog_transmittance(np.ones(2), 25.0, 30.0, sky_depth_m=-1.0)


def test_fog_radiance_of_a_uniform_environment_is_that_radiance():
    env = EnvironmentMap(np.full((16, 32, 3), 0.7, np.float32), np.array([0.0, -1.0, 0.0]))
    app = build_streak_appearance(
        env, (0, 1, 0), 1 / 60, elevations_deg=(0.0,), n_phases=2, width=8, length=8
    )
    np.testing.assert_allclose(fog_radiance(app), 0.7, rtol=1e-5)
