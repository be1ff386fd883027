"""Streaks lit per view direction (issue 15 §3): a drop at the edge of a wide view refracts the
environment turned by its azimuth, as the ray tracer sees it."""

from __future__ import annotations

import numpy as np

from compositor.gl.renderer import sprite_mean_radiance
from compositor.optics import sphere_sprite
from compositor.optics.envmap import EnvironmentMap
from compositor.rain.appearance import build_streak_appearance, view_azimuths_deg
from compositor.scene.camera import Intrinsics

UP = np.array([0.0, -1.0, 0.0])
FALL = -UP
SMALL = dict(elevations_deg=(0.0,), n_phases=2, width=8, length=8, rays_along=12)


def _lit_from_the_left(h: int = 32) -> EnvironmentMap:
    """Dim everywhere, a broad light toward the camera's left (-x): 0.02 + 5 max(0, -x)^4."""
    env = EnvironmentMap(np.zeros((h, 2 * h, 3), np.float32), UP)
    rows, cols = np.mgrid[0:h, 0 : 2 * h] + 0.5
    d = env.uv_to_directions(cols, rows)
    lat = 0.02 + 5.0 * np.maximum(0.0, -d[..., 0]) ** 4
    return EnvironmentMap(np.repeat(lat[..., None], 3, -1).astype(np.float32), UP)


def _layer_radiance(app, view_dir) -> float:
    """Coverage-weighted mean radiance of the layers a drop seen along view_dir gets (all phases)."""
    layers = app.layer_for(
        np.repeat(np.asarray(view_dir, float)[None], app.n_phases, 0), np.arange(app.n_phases)
    )
    w = app.coverage[layers].astype(np.float64)
    return float((w[..., None] * app.textures[layers]).sum() / w.sum() / 3.0)


def _edges_of_a_90_degree_view():
    k = Intrinsics.from_fov(160, 90, 90.0)
    border = np.array(
        [((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0) for x in (0, 80, 160) for y in (0, 45, 90)]
    )
    left = np.array([(0.0 - k.cx) / k.fx, 0.0, 1.0])
    right = np.array([(160.0 - k.cx) / k.fx, 0.0, 1.0])
    return border, left / np.linalg.norm(left), right / np.linalg.norm(right)


def test_the_left_drop_is_brighter_by_the_ray_tracers_ratio():
    env = _lit_from_the_left()
    border, left, right = _edges_of_a_90_degree_view()
    azimuths = view_azimuths_deg(border, FALL)
    assert azimuths.min() <= -45.0 + 1e-9 and azimuths.max() >= 45.0 - 1e-9
    app = build_streak_appearance(env, FALL, 1 / 60, azimuths_deg=azimuths, **SMALL)
    ratio_db = _layer_radiance(app, left) / _layer_radiance(app, right)
    # the reference: a water sphere ray-traced along each drop's own view direction
    ratio_rt = float(
        sprite_mean_radiance(sphere_sprite(env, left)).mean()
        / sprite_mean_radiance(sphere_sprite(env, right)).mean()
    )
    assert ratio_rt > 1.5  # the scene's light is on the left: it matters
    assert abs(ratio_db / ratio_rt - 1.0) < 0.10
    # the check has teeth: the database of the optical axis alone lights both drops alike
    axis_only = build_streak_appearance(env, FALL, 1 / 60, **SMALL)
    ratio_axis = _layer_radiance(axis_only, left) / _layer_radiance(axis_only, right)
    assert abs(ratio_axis / ratio_rt - 1.0) > 0.10


def test_azimuths_span_the_view_at_most_15_degrees_apart():
    border, _, _ = _edges_of_a_90_degree_view()
    az = view_azimuths_deg(border, FALL)
    assert np.all(np.diff(az) <= 15.0 + 1e-9) and np.allclose(az, -az[::-1])
    k = Intrinsics.from_fov(640, 360, 60.0)
    border60 = np.array([((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0) for x in (0, 640) for y in (0, 360)])
    assert view_azimuths_deg(border60, FALL).size == 5  # +-30 deg in 15 deg steps
