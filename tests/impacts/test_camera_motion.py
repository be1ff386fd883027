"""The splash simulator with a camera track (CameraMotion): the births' stand-in frames, and the
shot-frame simulation of a locked-off camera equals the camera-frame one (rigid invariance)."""

from __future__ import annotations

import numpy as np
import pytest
from impacts_helpers import patch_geometry, plane_geometry
from scipy.spatial.transform import Rotation

from compositor.impacts import CameraMotion, SplashSimulator, splash_event_table
from compositor.splash import load_material

FPS = 24.0
#: Positions through a rigid transform and back, in float64 at ~10 m: rounding ~1e-14 m; 0.1 µm
#: leaves room for the matrix products' summation order and is 10^4 below the 1 mm that matters.
TOL_M = 1e-7
#: The renderer's droplet positions are float32: ~1 µm at 10 m.
TOL_F32_M = 1e-5


@pytest.fixture(scope="module")
def scene():
    geometry, _ = plane_geometry(materials={0: load_material("wood")})
    return geometry


def _locked_off(geometry, shot_from_camera):
    """A camera that never moves, whose shot frame is ``shot_from_camera`` away from its camera frame."""
    m = np.asarray(shot_from_camera, np.float64)
    return CameraMotion(
        geometry_of=lambda n: geometry,
        shot_from_camera=lambda frame: m,
        frame_numbers=list(range(1, 40)),
        up_shot=m[:3, :3] @ np.asarray(geometry.up_cam, np.float64),
        world_from_shot=np.eye(4),
    )


def test_birth_frames_outside_the_input_stand_in_for_the_nearest_earlier_one():
    cam = CameraMotion(None, None, [3, 4, 5, 7], np.array([0.0, -1.0, 0.0]), np.eye(4))
    # the warm-up before the first frame takes the first; a gap the frame before it; past the end the last
    assert [cam.birth_frame(f) for f in (-10, 2, 3, 6, 7, 8, 100)] == [3, 3, 3, 5, 7, 7, 7]


def test_a_locked_off_camera_in_any_shot_frame_gives_the_static_splashes(scene):
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec([0.3, -0.8, 0.2]).as_matrix()
    m[:3, 3] = [1.5, -2.0, 7.0]
    static = SplashSimulator(scene, 20.0, FPS, 0.5 / FPS, seed=4)
    moved = SplashSimulator(scene, 20.0, FPS, 0.5 / FPS, seed=4, camera=_locked_off(scene, m))
    for k in (10, 11):
        a, b = static.particle_table(k), moved.particle_table(k)
        assert len(a) > 100
        assert np.array_equal(a.id, b.id) and np.array_equal(a.event, b.event)
        np.testing.assert_allclose(b.position_cam_m, a.position_cam_m, rtol=0, atol=TOL_M)
        np.testing.assert_allclose(b.velocity_m_s, a.velocity_m_s, rtol=0, atol=TOL_M)
        np.testing.assert_allclose(b.world_from_camera_m, m, rtol=0, atol=1e-12)
        ea, eb = splash_event_table(static, k), splash_event_table(moved, k)
        assert len(ea) > 3 and np.array_equal(ea.event, eb.event) and np.array_equal(ea.crown, eb.crown)
        np.testing.assert_allclose(eb.position_cam_m, ea.position_cam_m, rtol=0, atol=TOL_M)
        np.testing.assert_allclose(eb.normal_cam, ea.normal_cam, rtol=0, atol=TOL_M)
        # the drawn droplets: the same, except that the moving path leaves the rare droplet
        # behind the surface in its last landing step to the renderer's depth test
        da, db = static.droplets_for_exposure(k)[0], moved.droplets_for_exposure(k)[0]
        pa, pb = da.positions_cam_m, db.positions_cam_m
        assert pa.shape == pb.shape and np.isfinite(pa).sum() > 1000
        both = np.isfinite(pa[..., 0]) & np.isfinite(pb[..., 0])
        assert np.all(np.isfinite(pb[..., 0])[np.isfinite(pa[..., 0])])
        assert both.sum() > 0.99 * np.isfinite(pb[..., 0]).sum()
        np.testing.assert_allclose(pb[both], pa[both], rtol=0, atol=TOL_F32_M)


def test_a_locked_off_camera_in_any_shot_frame_gives_the_static_crowns():
    # a 10-degree view of the ground: crowns of a few pixels, drawn
    geometry, _ = patch_geometry(materials={0: load_material("wood")})
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec([-0.5, 0.4, 1.1]).as_matrix()
    m[:3, 3] = [-3.0, 0.5, 2.0]
    static = SplashSimulator(geometry, 50.0, FPS, 0.5 / FPS, seed=2)
    moved = SplashSimulator(geometry, 50.0, FPS, 0.5 / FPS, seed=2, camera=_locked_off(geometry, m))
    drawn = 0
    for k in range(10, 16):
        ca, cb = static.crowns_for_exposure(k), moved.crowns_for_exposure(k)
        assert ca.n_triangles == cb.n_triangles and np.array_equal(ca.subframe, cb.subframe)
        np.testing.assert_allclose(cb.vertices_cam_m, ca.vertices_cam_m, rtol=0, atol=TOL_F32_M)
        drawn += ca.n_triangles
    assert drawn > 0
