"""Drips land where and when they should; ballistics with and without drag."""

from __future__ import annotations

import numpy as np
import pytest
from impacts_helpers import patch_geometry
from scipy.integrate import solve_ivp

from compositor.errors import SettingsError
from compositor.impacts import Drip, SplashSettings, SplashSimulator
from compositor.impacts._ballistics import (
    ballistic_state,
    drag_constant_per_m,
    drop_speed_after_fall_m_s,
    landing_age_s,
)
from compositor.rain.drops import terminal_speed_m_s
from compositor.splash import load_material

FPS = 24.0
G = 9.81


@pytest.fixture(scope="module")
def wood():
    return load_material("wood")


def _speed_after_fall_ode(height_m, vt):
    """Integrate dv/dh = g (1 - v^2/vt^2) / v from rest (in time, to avoid v = 0)."""

    def rhs(_t, y):
        return [y[1], G * (1 - y[1] ** 2 / vt**2)]

    def landed(_t, y):
        return y[0] - height_m

    landed.terminal = True
    sol = solve_ivp(rhs, (0, 100), [0.0, 0.0], events=landed, rtol=1e-10, atol=1e-12)
    return sol.y_events[0][0][1], sol.t_events[0][0]


@pytest.mark.parametrize("height_m", [0.05, 0.5, 3.0, 20.0])
def test_drip_impact_speed_from_height_with_drag(height_m):
    vt = float(terminal_speed_m_s(4.0))
    expected, _ = _speed_after_fall_ode(height_m, vt)
    assert drop_speed_after_fall_m_s(height_m, vt) == pytest.approx(expected, rel=1e-6)
    assert drop_speed_after_fall_m_s(height_m, vt) < min(vt, np.sqrt(2 * G * height_m))


def test_drips_land_where_and_when_they_should(wood):
    geometry, normal = patch_geometry(materials={0: wood})
    metal = load_material("metal")
    drips = [Drip((20.5, 30.25), 2.0, 5.0, 4.0, None), Drip((40.0, 12.0), 0.3, 3.0, 3.0, "metal")]
    sim = SplashSimulator(geometry, 0.0, FPS, 0.5 / FPS, seed=3, drips=drips)
    frames = range(0, 48)  # 2 s
    imps = [sim.impacts_for_frame(k) for k in frames]
    assert all(np.all(i.is_drip) for i in imps)
    times = np.concatenate([i.time_s for i in imps])
    xy = np.concatenate([i.pixel_xy for i in imps])
    pos = np.concatenate([i.position_cam_m for i in imps])
    speed = np.concatenate([i.impact_speed_m_s for i in imps])
    material = np.concatenate([i.material_id for i in imps])
    for d, (drip, rate) in enumerate(zip(drips, (5.0, 3.0), strict=True)):
        mine = np.all(np.isclose(xy, drip.pixel_xy), axis=1)
        t = np.sort(times[mine])
        assert mine.sum() in (int(2 * rate), int(2 * rate) + 1)
        np.testing.assert_allclose(np.diff(t), 1.0 / rate, rtol=1e-9)
        # every impact is inside the frame that reports it
        for k, imp in zip(frames, imps, strict=True):
            assert np.all((imp.time_s >= k / FPS) & (imp.time_s < (k + 1) / FPS))
        # where: on the surface, projecting to the drip's image point
        np.testing.assert_allclose(
            geometry.intrinsics.project(pos[mine]), np.broadcast_to(drip.pixel_xy, (mine.sum(), 2)), atol=1e-6
        )
        np.testing.assert_allclose(pos[mine] @ normal, -1.5, atol=1e-5)
        vt = float(terminal_speed_m_s(drip.drop_diameter_mm))
        np.testing.assert_allclose(speed[mine], _speed_after_fall_ode(drip.fall_height_m, vt)[0], rtol=1e-6)
        if d == 1:
            assert np.all(material[mine] >= 1_000_000)
            assert sim.materials[int(material[mine][0])].name == metal.name
        else:
            assert np.all(material[mine] == 0)
    # the drips splash: droplets appear in the exported particles of their impact frames
    k = int(np.floor(times.min() * FPS))
    _, table = sim.droplets_for_exposure(k)
    assert len(table) > 0


def test_drip_outside_the_image_is_a_settings_error(wood):
    geometry, _ = patch_geometry(materials={0: wood})
    with pytest.raises(SettingsError, match="outside"):
        SplashSimulator(geometry, 0.0, FPS, 0.02, drips=[Drip((500.0, 3.0), 1.0, 1.0)])


def test_ballistic_parabola_and_drag():
    p0 = np.array([[0.0, 0.0, 3.0]])
    v0 = np.array([[1.0, -2.0, 0.5]])
    up = np.array([0.0, -1.0, 0.0])
    ages = np.array([[0.0], [0.1], [0.25]])
    pos, vel = ballistic_state(p0, v0, ages, up)
    t = ages[:, :, None]
    np.testing.assert_allclose(pos, p0 + v0 * t + 0.5 * np.array([0, G, 0]) * t**2, atol=1e-12)
    np.testing.assert_allclose(vel, v0 + np.array([0, G, 0]) * t, atol=1e-12)
    # negligible drag reproduces the parabola; real drag slows the droplet
    pos_tiny, _ = ballistic_state(p0, v0, ages, up, drag_per_m=np.array([1e-9]))
    np.testing.assert_allclose(pos_tiny, pos, atol=1e-7)
    k = drag_constant_per_m(np.array([0.2e-3]))
    _, vel_drag = ballistic_state(p0, v0, np.array([[3.0]]), up, drag_per_m=k)
    # a small droplet falls at its terminal speed sqrt(g / k) after 3 s
    assert np.linalg.norm(vel_drag[0, 0]) == pytest.approx(np.sqrt(G / k[0]), rel=1e-3)
    # wind drift: the droplet ends up moving with the air horizontally
    wind = np.array([2.0, 0.0, 0.0])
    _, vel_wind = ballistic_state(p0, v0, np.array([[3.0]]), up, drag_per_m=k, wind_m_s=wind)
    assert vel_wind[0, 0, 0] == pytest.approx(2.0, rel=1e-3)


def test_landing_age_on_a_plane_matches_the_analytic_flight_time(wood):
    geometry, normal = patch_geometry(materials={0: wood})
    imp = SplashSimulator(geometry, 30.0, FPS, 0.02, seed=1).impacts_for_frame(0)
    rng = np.random.default_rng(0)
    n = min(50, len(imp))
    p0 = imp.position_cam_m[:n] + 1e-4 * normal
    theta = np.radians(rng.uniform(20, 70, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    right = np.array([1.0, 0.0, 0.0])
    fwd = np.cross(right, normal)
    speed = 1.0
    v0 = speed * (
        np.cos(theta)[:, None] * (np.cos(phi)[:, None] * right + np.sin(phi)[:, None] * fwd)
        + np.sin(theta)[:, None] * normal
    )
    landing = landing_age_s(p0, v0, geometry, 1.0)
    h0 = p0 @ normal + 1.5
    vz = v0 @ normal
    t_flight = (vz + np.sqrt(vz**2 + 2 * G * h0)) / G
    # droplets that stay in view for the whole flight (leaving the view also ends a droplet)
    frac = np.linspace(0, 1, 200)[:, None, None]
    tt = frac * t_flight[None, :, None]
    path = p0[None] + v0[None] * tt - 0.5 * G * normal * tt**2
    xy_path = geometry.intrinsics.project(path)
    size = [geometry.intrinsics.width, geometry.intrinsics.height]
    inside = np.all((xy_path >= 0) & (xy_path < size), axis=(0, 2))
    assert inside.sum() > 10
    np.testing.assert_allclose(landing[inside], t_flight[inside], atol=1.01e-3)  # the 1 ms grid
    assert np.all(landing[inside] >= t_flight[inside] - 1e-9)  # never before it lands


def test_drag_option_takes_energy_from_the_droplets(wood):
    geometry, _ = patch_geometry(materials={0: wood})
    short = dict(lod=False, max_droplet_age_s=0.15)
    base = SplashSimulator(geometry, 30.0, FPS, 0.02, seed=1, settings=SplashSettings(**short))
    drag = SplashSimulator(geometry, 30.0, FPS, 0.02, seed=1, settings=SplashSettings(drag=True, **short))
    _, t0 = base.droplets_for_exposure(3)
    _, t1 = drag.droplets_for_exposure(3)
    key0 = {(int(e), int(d)): i for i, (e, d) in enumerate(zip(t0.event, t0.droplet, strict=True))}
    pairs = [
        (key0[(int(e), int(d))], j)
        for j, (e, d) in enumerate(zip(t1.event, t1.droplet, strict=True))
        if (int(e), int(d)) in key0
    ]
    assert len(pairs) > 1000  # the same droplets ...
    i, j = np.array(pairs).T
    np.testing.assert_array_equal(t0.age_s[i], t1.age_s[j])
    older = t0.age_s[i] > 0.01

    # ... that lose mechanical energy to the air (without drag it is conserved)
    def energy(t, idx):
        return 0.5 * np.sum(t.velocity_m_s[idx] ** 2, axis=1) + G * (t.position_cam_m[idx] @ geometry.up_cam)

    e0, e1 = energy(t0, i), energy(t1, j)
    assert np.all(e1[older] <= e0[older] + 1e-9)
    assert np.mean(e0[older] - e1[older]) > 1e-3
