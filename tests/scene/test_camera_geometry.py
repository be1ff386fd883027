"""Camera intrinsics, back-projection, normals and inclination (docs/design.md §3-4)."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from compositor.errors import SettingsError
from compositor.optics.envmap import EnvironmentMap
from compositor.scene.camera import Intrinsics, normalise_up, up_from_pitch
from compositor.scene.geometry import backproject, build_scene_geometry, inclination_deg


def ground_depth(K: Intrinsics, height_m: float, up=(0.0, -1.0, 0.0)) -> np.ndarray:
    """Planar depth of a horizontal ground plane height_m below the camera (analytic)."""
    rays = K.rays()
    down = -np.asarray(up)
    # point = z * ray, on plane: (z * ray) . down = height
    with np.errstate(divide="ignore"):
        z = height_m / (rays @ down)
    z[~(z > 0)] = np.nan
    return z.astype(np.float32)


def inclined_plane_depth(K, point, normal):
    rays = K.rays()
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (np.asarray(point) @ normal) / (rays @ normal)
    z[~(z > 0)] = np.nan
    return z.astype(np.float32)


def test_fov_and_focal_agree():
    K = Intrinsics.from_fov(1920, 1080, 60.0)
    assert_allclose(K.fx, 960 / math.tan(math.radians(30)))
    assert_allclose(K.horizontal_fov_deg, 60.0)
    assert K.cx == 960 and K.cy == 540


@pytest.mark.parametrize("bad", [0.0, -5.0, 180.0, float("nan")])
def test_bad_fov_is_a_settings_error(bad):
    with pytest.raises(SettingsError, match="--fov"):
        Intrinsics.from_fov(64, 48, bad)


def test_project_inverts_backprojection():
    K = Intrinsics.from_fov(64, 48, 70.0)
    depth = np.full((48, 64), 3.0, np.float32)
    g = build_scene_geometry(depth, K, np.array([0.0, -1.0, 0.0]))
    px = K.project(g.points_cam_m)
    cols, rows = np.meshgrid(np.arange(64) + 0.5, np.arange(48) + 0.5)
    assert_allclose(px[..., 0], cols, atol=1e-4)
    assert_allclose(px[..., 1], rows, atol=1e-4)


def test_backproject_is_the_rays_times_the_depth_in_every_band():
    """Banded back-projection = the (H, W, 3) ray grid times the depth, rounded once to float32.

    37 rows is not a whole number of bands; the NaN holes stay NaN. Exact equality: both are
    one float64 product rounded to float32.
    """
    K = Intrinsics.from_fov(53, 37, 65.0)
    depth = np.random.default_rng(7).uniform(0.5, 80.0, (37, 53)).astype(np.float32)
    depth[5:9, 10:20] = np.nan
    expected = (K.rays() * depth.astype(np.float64)[..., None]).astype(np.float32)
    points = backproject(depth, K)
    assert points.dtype == np.float32 and points.shape == (37, 53, 3)
    assert_array_equal(points, expected)
    assert np.isnan(points[5:9, 10:20]).all()


def test_ground_plane_normal_is_up_and_head_on():
    K = Intrinsics.from_fov(96, 64, 60.0)
    up = np.array([0.0, -1.0, 0.0])
    g = build_scene_geometry(ground_depth(K, 1.5), K, up)
    valid = np.isfinite(g.normals_cam[..., 0])
    assert valid.sum() > 0.3 * valid.size
    assert_allclose(g.normals_cam[valid], np.broadcast_to(up, (valid.sum(), 3)), atol=1e-4)
    alpha = inclination_deg(g.normals_cam[valid], -up)
    assert_allclose(alpha, 0.0, atol=0.05)


def test_pixel_areas_sum_to_the_visible_ground_area():
    """Sum of per-pixel areas = the area of the ground seen between two image rows (analytic)."""
    K = Intrinsics.from_fov(80, 60, 60.0)
    h = 1.5
    g = build_scene_geometry(ground_depth(K, h), K, np.array([0.0, -1.0, 0.0]))
    row0, row1 = 40, 55
    area = np.nansum(g.pixel_area_m2[row0:row1])

    # analytic: ground between the rays through row edges, width across the image at each depth
    def z_of(row_edge):
        return h * K.fy / (row_edge - K.cy)

    z0, z1 = z_of(row0), z_of(row1)
    # ground area = ∫ width(z) dz with width(z) = W z / fx
    exact = K.width / K.fx * (z0**2 - z1**2) / 2
    assert_allclose(area, exact, rtol=0.03)


def test_inclined_plane_inclination():
    K = Intrinsics.from_fov(96, 64, 60.0)
    tilt = math.radians(30.0)
    # plane through (0, 1, 4) whose normal is tilted 30° from up toward the camera (-z)
    up = np.array([0.0, -1.0, 0.0])
    n = np.array([0.0, -math.cos(tilt), -math.sin(tilt)])
    g = build_scene_geometry(inclined_plane_depth(K, [0.0, 1.0, 4.0], n), K, up)
    valid = np.isfinite(g.normals_cam[..., 0])
    alpha = inclination_deg(g.normals_cam[valid], -up)
    assert_allclose(np.median(alpha), 30.0, atol=0.05)


def test_normals_do_not_smear_across_depth_edges():
    K = Intrinsics.from_fov(64, 48, 60.0)
    depth = np.full((48, 64), 10.0, np.float32)
    depth[:, 32:] = 2.0  # a box face in front of a wall
    g = build_scene_geometry(depth, K, np.array([0.0, -1.0, 0.0]))
    # both sides of the edge are fronto-parallel planes: normals exactly -z, none tilted by the edge
    valid = np.isfinite(g.normals_cam[..., 0])
    assert valid[:, 30:34].all()
    assert_allclose(g.normals_cam[valid], np.broadcast_to([0, 0, -1], (valid.sum(), 3)), atol=1e-5)


def test_a_one_pixel_sliver_has_no_normal_and_holes_never_crash():
    K = Intrinsics.from_fov(32, 24, 60.0)
    depth = np.full((24, 32), 10.0, np.float32)
    depth[:, 16] = 1.0
    depth[5:8, 5:8] = np.nan
    g = build_scene_geometry(depth, K, np.array([0.0, -1.0, 0.0]))
    assert np.isnan(g.normals_cam[:, 16]).all()
    assert np.isnan(g.pixel_area_m2[5:8, 5:8]).all()


def test_pitch_and_up():
    assert_allclose(up_from_pitch(0.0), [0, -1, 0])
    u = up_from_pitch(30.0)
    assert_allclose(u, [0, -math.cos(math.radians(30)), -math.sin(math.radians(30))])
    assert_allclose(normalise_up((0, -2, 0)), [0, -1, 0])
    with pytest.raises(SettingsError):
        normalise_up((0, 0, 0))
    with pytest.raises(SettingsError):
        up_from_pitch(120.0)


def test_envmap_convention_round_trips_and_looks_forward_in_the_middle():
    env = EnvironmentMap(np.zeros((16, 32, 3), np.float32), up_from_pitch(10.0))
    rng = np.random.default_rng(0)
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    col, row = env.directions_to_uv(d)
    assert_allclose(env.uv_to_directions(col, row), d, atol=1e-9)
    # straight up is the top row, the camera's right is right of centre
    col, row = env.directions_to_uv(env.up_cam[None])
    assert row[0] == pytest.approx(0.0, abs=1e-9)
    col, row = env.directions_to_uv(np.array([[1.0, 0.0, 0.0]]))
    assert col[0] == pytest.approx(24.0)
    assert_allclose(env.solid_angle_weights().sum(), 4 * math.pi)


def test_envmap_radiance_is_bilinear_and_exact_on_texel_centres():
    img = np.random.default_rng(1).random((8, 16, 3)).astype(np.float32)
    env = EnvironmentMap(img, np.array([0.0, -1.0, 0.0]))
    cols, rows = np.meshgrid(np.arange(16) + 0.5, np.arange(8) + 0.5)
    d = env.uv_to_directions(cols, rows)
    assert_allclose(env.radiance(d), img, atol=1e-5)
