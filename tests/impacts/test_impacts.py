"""Rain impacts on the depth surface: rate, Poisson statistics, times, sizes, determinism,
materials at label boundaries, wind and moving surfaces."""

from __future__ import annotations

import numpy as np
import pytest
from impacts_helpers import patch_geometry, plane_geometry
from scipy import stats

from compositor.impacts import SplashSettings, SplashSimulator
from compositor.rain.drops import diameter_cdf, drop_flux_per_m2_s, terminal_speed_m_s
from compositor.splash import load_material

FPS = 24.0


@pytest.fixture(scope="module")
def wood():
    return load_material("wood")


@pytest.fixture(scope="module")
def plastic():
    return load_material("plastic")


def _ground_coords(points, up):
    """(right, forward) coordinates on the ground of camera-frame points (level roll)."""
    fwd = np.array([0.0, 0.0, 1.0]) - up[2] * up
    fwd /= np.linalg.norm(fwd)
    return points[:, 0], points @ fwd


def _square_counts(rain_rate, frames, wood, offset=0):
    geometry, _ = plane_geometry(materials={0: wood})
    sim = SplashSimulator(geometry, rain_rate, FPS, 0.5 / FPS, seed=11)
    counts = []
    times = []
    for k in range(offset, offset + frames):
        imp = sim.impacts_for_frame(k)
        right, fwd = _ground_coords(imp.position_cam_m, geometry.up_cam)
        inside = (np.abs(right) < 0.5) & (fwd > 2.5) & (fwd < 3.5)
        counts.append(int(inside.sum()))
        times.append(imp.time_s * FPS - k)
    return np.array(counts), np.concatenate(times)


def _poisson_p(observed, mean):
    lo = stats.poisson.cdf(observed, mean)
    hi = stats.poisson.sf(observed - 1, mean)
    return min(1.0, 2.0 * min(lo, hi))


@pytest.mark.parametrize("rain_rate, frames", [(5.0, 100), (40.0, 30)])
def test_impacts_per_area_and_time_track_the_rain_rate(wood, rain_rate, frames):
    counts, _ = _square_counts(rain_rate, frames, wood)
    expected = drop_flux_per_m2_s(rain_rate) * 1.0 * frames / FPS  # drops per m^2 s x 1 m^2 x time
    assert _poisson_p(counts.sum(), expected) > 0.01
    # over-dispersion check: Poisson counts have variance = mean (chi-square dispersion index)
    d = np.sum((counts - counts.mean()) ** 2) / counts.mean()
    p_disp = stats.chi2.sf(d, frames - 1)
    assert 0.005 < p_disp < 0.995


@pytest.mark.parametrize("rain_rate, frames", [(5.0, 100), (40.0, 30)])
def test_impact_rate_check_fails_for_a_rate_off_by_5_percent(wood, rain_rate, frames):
    counts, _ = _square_counts(rain_rate, frames, wood)
    expected = drop_flux_per_m2_s(rain_rate) * frames / FPS
    assert _poisson_p(counts.sum(), 1.05 * expected) < 0.01
    assert _poisson_p(counts.sum(), 0.95 * expected) < 0.01


def test_impact_times_uniform_in_the_frame(wood):
    _, phase = _square_counts(20.0, 3, wood)
    assert phase.min() >= 0 and phase.max() < 1
    assert stats.kstest(phase, stats.uniform(0, 1).cdf).pvalue > 0.01
    assert stats.kstest(phase, stats.uniform(0, 1.05).cdf).pvalue < 0.01


def test_impact_diameters_are_flux_weighted(wood):
    geometry, _ = plane_geometry(materials={0: wood})
    sim = SplashSimulator(geometry, 20.0, FPS, 0.5 / FPS, seed=2)
    d = np.concatenate([sim.impacts_for_frame(k).drop_diameter_mm for k in range(3)])
    assert d.size > 3000
    assert stats.kstest(d, lambda x: diameter_cdf(x, 20.0, flux_weighted=True)).pvalue > 0.01
    assert stats.kstest(d, lambda x: diameter_cdf(x, 20.0, flux_weighted=False)).pvalue < 0.01


def test_impact_speed_is_terminal_speed_head_on(wood):
    geometry, _ = plane_geometry(materials={0: wood})
    imp = SplashSimulator(geometry, 10.0, FPS, 0.02, seed=2).impacts_for_frame(0)
    np.testing.assert_allclose(imp.impact_speed_m_s, terminal_speed_m_s(imp.drop_diameter_mm), rtol=1e-12)
    np.testing.assert_allclose(imp.fall_direction_cam, np.broadcast_to(-geometry.up_cam, (len(imp), 3)))
    assert np.all(imp.alpha_deg < 0.5)  # flat ground: head-on (finite-difference normals)


def test_impacts_deterministic_per_seed_and_frame(wood):
    geometry, _ = plane_geometry(width=160, height=100, materials={0: wood})  # several tiles
    a = SplashSimulator(geometry, 10.0, FPS, 0.02, seed=5)
    b = SplashSimulator(geometry, 10.0, FPS, 0.02, seed=5)
    first = a.impacts_for_frame(7)
    a.impacts_for_frame(8)
    again = a.impacts_for_frame(7)
    alone = b.impacts_for_frame(7)
    for other in (again, alone):
        np.testing.assert_array_equal(first.position_cam_m, other.position_cam_m)
        np.testing.assert_array_equal(first.time_s, other.time_s)
        np.testing.assert_array_equal(first.event, other.event)
    c = SplashSimulator(geometry, 10.0, FPS, 0.02, seed=6).impacts_for_frame(7)
    assert len(c) != len(first) or not np.array_equal(c.position_cam_m, first.position_cam_m)
    assert not np.array_equal(a.impacts_for_frame(8).time_s[:10], first.time_s[:10])


def test_impact_positions_lie_in_their_pixel_on_the_surface(wood):
    geometry, normal = plane_geometry(materials={0: wood})
    imp = SplashSimulator(geometry, 10.0, FPS, 0.02, seed=3).impacts_for_frame(0)
    xy = geometry.intrinsics.project(imp.position_cam_m)
    np.testing.assert_allclose(xy, imp.pixel_xy, atol=1e-6)
    np.testing.assert_allclose(imp.position_cam_m @ normal, -1.5, atol=2e-5)  # on the plane


def test_splash_on_a_material_boundary_uses_its_own_pixels_material(wood, plastic):
    geometry, _ = patch_geometry(materials={})
    labels = np.where(np.isfinite(geometry.depth_m), 1, -1).astype(np.int32)
    labels[:, 32:] = np.where(labels[:, 32:] >= 0, 2, -1)
    geometry, _ = patch_geometry(labels=labels, materials={1: wood, 2: plastic})
    settings = SplashSettings(max_droplet_age_s=0.02, lod=False)
    sim = SplashSimulator(geometry, 50.0, FPS, 0.5 / FPS, seed=4, settings=settings)
    per_event = {1: [], 2: []}
    for k in range(20):
        imp = sim.impacts_for_frame(k)
        cols = np.floor(imp.pixel_xy[:, 0]).astype(int)
        rows = np.floor(imp.pixel_xy[:, 1]).astype(int)
        np.testing.assert_array_equal(imp.material_id, labels[rows, cols])
        _, table = sim.droplets_for_exposure(k)
        born = table.birth_frame == k
        index = {int(e): i for i, e in enumerate(imp.event)}
        rows_of = np.array([index[int(e)] for e in table.event[born]])
        np.testing.assert_array_equal(table.material_id[born], imp.material_id[rows_of])
        near = np.abs(imp.pixel_xy[:, 0] - 32.0) < 3.0  # impacts within 3 px of the boundary
        counts = np.bincount(rows_of, minlength=len(imp))
        for label in (1, 2):
            per_event[label].extend(counts[near & (imp.material_id == label)])
    assert len(per_event[1]) > 20 and len(per_event[2]) > 20
    assert np.mean(per_event[1]) > 4.0 * np.mean(per_event[2])


def test_wind_and_moving_surface_tilt_the_impact(wood):
    geometry, _ = plane_geometry(materials={0: wood})
    wind = np.array([3.0, 0.0, 0.0])  # camera x is horizontal (no roll)
    imp = SplashSimulator(geometry, 10.0, FPS, 0.02, seed=1, wind_m_s=wind).impacts_for_frame(0)
    vt = terminal_speed_m_s(imp.drop_diameter_mm)
    np.testing.assert_allclose(imp.alpha_deg, np.degrees(np.arctan2(3.0, vt)), atol=0.5)
    np.testing.assert_allclose(imp.impact_speed_m_s, np.hypot(3.0, vt), rtol=1e-9)
    moving, _ = plane_geometry(materials={0: wood}, surface_velocity={0: -wind})
    imp2 = SplashSimulator(moving, 10.0, FPS, 0.02, seed=1).impacts_for_frame(0)
    np.testing.assert_allclose(
        imp2.alpha_deg, np.degrees(np.arctan2(3.0, terminal_speed_m_s(imp2.drop_diameter_mm))), atol=0.5
    )
    # the relative impact direction points the splash's phi = 0 downwind on flat ground
    assert np.all(imp.fall_direction_cam[:, 0] > 0)


def test_no_rain_on_surfaces_without_material_or_facing_away(wood):
    geometry, _ = plane_geometry(materials={0: None})
    assert len(SplashSimulator(geometry, 10.0, FPS, 0.02, seed=1).impacts_for_frame(0)) == 0
    ceiling, _ = plane_geometry(materials={0: wood}, pitch_deg=-35.0, camera_height_m=-1.5)
    assert len(SplashSimulator(ceiling, 10.0, FPS, 0.02, seed=1).impacts_for_frame(0)) == 0
