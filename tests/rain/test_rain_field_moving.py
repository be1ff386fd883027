"""The drop field seen from a moving camera: world-locked drops, camera motion in the blur.

The references are analytic: a streak's 3D extent is the drop's fall velocity minus the
camera's velocity times the exposure; under a pure rotation about the camera centre every
image point moves by the homography K R K^-1 whatever its depth; thinning keeps the expected
coverage (Marshall-Palmer optical depth) for a camera looking away from the reference one.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from compositor.rain import drops
from compositor.rain.field import DropField
from compositor.scene.camera import Intrinsics

K = Intrinsics.from_fov(64, 48, 60.0)
LEVEL_UP = np.array([0.0, -1.0, 0.0])
EXPOSURE_S = 1 / 48


def _translation(t_m) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t_m
    return m


def _pan(angle_rad: float) -> np.ndarray:
    """Camera turned about its own (camera) y axis; rigid transform camera -> shot frame."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    m = np.eye(4)
    m[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    return m


def _project(p: np.ndarray) -> np.ndarray:
    return np.stack([K.fx * p[:, 0] / p[:, 2] + K.cx, K.fy * p[:, 1] / p[:, 2] + K.cy], axis=1)


def test_streaks_combine_fall_velocity_and_camera_velocity():
    camera_velocity = np.array([6.0, 0.0, 9.0])  # a fast dolly forward and sideways, m/s
    t_open = 0.5
    shot_from_cam = [_translation(camera_velocity * t) for t in (t_open, t_open + EXPOSURE_S)]
    f = DropField(K, LEVEL_UP, 25.0, seed=4, far_m=12.0, max_drops=4000, shot_from_camera_m=shot_from_cam)
    cam_from_shot = [np.linalg.inv(m) for m in shot_from_cam]
    b = f.batch(
        t_open,
        EXPOSURE_S,
        camera_from_shot_open_m=cam_from_shot[0],
        camera_from_shot_close_m=cam_from_shot[1],
    )
    assert len(b) > 100
    start, end = b.start_cam_m.astype(np.float64), b.end_cam_m.astype(np.float64)
    speed = drops.terminal_speed_m_s(2e3 * b.radius_m.astype(np.float64))
    fall = -speed[:, None] * LEVEL_UP
    expected_end = start + (fall - camera_velocity) * EXPOSURE_S
    # float32 storage of positions a few metres away: ~1e-6 m
    np.testing.assert_allclose(end, expected_end, atol=2e-5)
    # the projected direction, as the issue states it: within 2 degrees
    d_img = _project(end) - _project(start)
    d_ref = _project(expected_end) - _project(start)
    long = np.linalg.norm(d_ref, axis=1) > 2.0
    ang = np.degrees(np.abs(np.arctan2(d_img[:, 1], d_img[:, 0]) - np.arctan2(d_ref[:, 1], d_ref[:, 0])))
    assert np.all(np.minimum(ang, 360.0 - ang)[long] < 2.0)


def test_the_check_sees_a_camera_velocity_left_out():
    camera_velocity = np.array([6.0, 0.0, 9.0])
    shot_from_cam = [_translation(camera_velocity * t) for t in (0.5, 0.5 + EXPOSURE_S)]
    f = DropField(K, LEVEL_UP, 25.0, seed=4, far_m=12.0, max_drops=4000, shot_from_camera_m=shot_from_cam)
    static_cam = np.linalg.inv(shot_from_cam[0])
    b = f.batch(0.5, EXPOSURE_S, camera_from_shot_open_m=static_cam, camera_from_shot_close_m=static_cam)
    start, end = b.start_cam_m.astype(np.float64), b.end_cam_m.astype(np.float64)
    speed = drops.terminal_speed_m_s(2e3 * b.radius_m.astype(np.float64))
    expected_end = start + (-speed[:, None] * LEVEL_UP - camera_velocity) * EXPOSURE_S
    assert np.abs(end - expected_end).max() > 0.1


def test_a_pure_rotation_moves_frozen_drops_along_the_rotation_flow():
    pan_rad = math.radians(30.0) * EXPOSURE_S / (1 / 48)  # 30 degrees during the exposure
    shot_from_cam = [_pan(0.0), _pan(pan_rad)]
    f = DropField(K, LEVEL_UP, 25.0, seed=1, far_m=10.0, max_drops=4000, shot_from_camera_m=shot_from_cam)
    # no rain motion: the drops stand still in the world
    f._slabs = [dataclasses.replace(s, velocity_cam_m_s=np.zeros_like(s.velocity_cam_m_s)) for s in f._slabs]
    cam_from_shot = [np.linalg.inv(m) for m in shot_from_cam]
    b = f.batch(
        0.0, EXPOSURE_S, camera_from_shot_open_m=cam_from_shot[0], camera_from_shot_close_m=cam_from_shot[1]
    )
    assert len(b) > 100
    x0 = _project(b.start_cam_m.astype(np.float64))
    x1 = _project(b.end_cam_m.astype(np.float64))
    # the rotation's image flow: x1 ~ K R^T K^-1 x0, independent of depth
    h = K.matrix @ cam_from_shot[1][:3, :3] @ np.linalg.inv(K.matrix)
    q = np.c_[x0, np.ones(len(x0))] @ h.T
    ok = q[:, 2] > 0
    np.testing.assert_allclose(x1[ok], q[ok, :2] / q[ok, 2:], atol=1e-3)
    assert np.median(np.abs(x1[:, 0] - x0[:, 0])) > 10.0  # the pan smears them sideways


def _coverage(f: DropField, cam_from_shot: np.ndarray, z_wall_m: float) -> float:
    b = f.batch(
        0.0, EXPOSURE_S, camera_from_shot_open_m=cam_from_shot, camera_from_shot_close_m=cam_from_shot
    )
    p = b.start_cam_m.astype(np.float64)
    z = p[:, 2]
    zz = np.where(z > 0, z, 1.0)
    x, y = K.fx * p[:, 0] / zz + K.cx, K.fy * p[:, 1] / zz + K.cy
    sel = (z >= f.near_m) & (z < z_wall_m) & (x >= 0) & (x < K.width) & (y >= 0) & (y < K.height)
    r_px = b.radius_m[sel] * K.fx / z[sel]
    return float(np.sum(b.weight[sel] * np.pi * r_px**2)) / (K.width * K.height)


@pytest.mark.parametrize("scale, inside", [(1.0, True), (1.05, False)])
def test_thinning_keeps_the_coverage_for_a_camera_that_looks_away(scale, inside):
    # the shot pans by 90 degrees; the last camera looks along the reference camera's +x
    poses = [_pan(a) for a in np.radians(np.linspace(0.0, 90.0, 7))]
    vals = []
    for seed in range(12):
        f = DropField(K, LEVEL_UP, 25.0, seed=seed, far_m=10.0, max_drops=30_000, shot_from_camera_m=poses)
        vals.append(_coverage(f, np.linalg.inv(poses[-1]), 10.0))
    mean, se = float(np.mean(vals)), float(np.std(vals, ddof=1) / math.sqrt(len(vals)))
    target = scale * drops.rain_optical_depth(25.0, 10.0 - 0.5)
    assert se < 0.012 * target  # 12 seeds: ~0.9 % measured, so a 5 % error is > 4 se
    assert (abs(mean - target) < 4.0 * se) == inside


def test_streak_layers_follow_the_view_direction_in_the_shot_frame():
    class Recorder:
        n_phases = 1
        oscillation_period_s = 1.0

        def __init__(self):
            self.parts = []

        def layer_for(self, dirs, phase):  # called once per slab
            self.parts.append(dirs)
            return np.zeros(len(dirs), np.int32)

    poses = [_pan(math.radians(40.0))] * 2
    f = DropField(K, LEVEL_UP, 25.0, seed=3, far_m=8.0, max_drops=3000, shot_from_camera_m=poses)
    rec = Recorder()
    cam = np.linalg.inv(poses[0])
    b = f.batch(0.0, EXPOSURE_S, rec, camera_from_shot_open_m=cam, camera_from_shot_close_m=cam)
    start = b.start_cam_m.astype(np.float64)
    shot_dirs = (start / np.linalg.norm(start, axis=1, keepdims=True)) @ cam[:3, :3]
    rec.dirs = np.concatenate(rec.parts)
    np.testing.assert_allclose(rec.dirs, shot_dirs, atol=1e-6)  # float32 positions: ~1e-7
    # the panned camera looks 40 degrees to the reference camera's right, and so do its drops
    # (weighted: slabs follow the reference camera's depth, so counts alone lean to one side)
    azimuth = np.degrees(np.arctan2(rec.dirs[:, 0], rec.dirs[:, 2]))
    assert np.average(azimuth, weights=b.weight) == pytest.approx(40.0, abs=4.0)
