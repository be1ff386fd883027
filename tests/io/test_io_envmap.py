"""Environment maps: reading lat-long HDRs and estimating one from the frame."""

from __future__ import annotations

import numpy as np
import pytest
from io_helpers import assert_one_line_naming, write_raw

from compositor.errors import InputError
from compositor.io import estimate_envmap, read_envmap
from compositor.optics.envmap import EnvironmentMap
from compositor.scene.camera import Intrinsics, up_from_pitch

LEVEL_UP = np.array([0.0, -1.0, 0.0])


def test_read_envmap_exr_and_hdr(tmp_path):
    rng = np.random.default_rng(4)
    latlong = rng.uniform(0.0, 20.0, (8, 16, 3)).astype(np.float32)
    write_raw(tmp_path / "env.exr", latlong)
    env = read_envmap(tmp_path / "env.exr", LEVEL_UP)
    assert isinstance(env, EnvironmentMap)
    np.testing.assert_array_equal(env.latlong, latlong)
    np.testing.assert_allclose(env.up_cam, LEVEL_UP)
    write_raw(tmp_path / "env.hdr", latlong)
    np.testing.assert_allclose(
        read_envmap(tmp_path / "env.hdr", LEVEL_UP).latlong, latlong, atol=0.13
    )  # RGBE: 8-bit mantissas, shared exponent (< 32)


def test_read_envmap_grey_and_negatives(tmp_path):
    grey = np.full((4, 8), 2.0, np.float32)
    grey[0, 0] = -1.0
    write_raw(tmp_path / "g.exr", grey, channels=["Y"])
    env = read_envmap(tmp_path / "g.exr", LEVEL_UP)
    assert env.latlong.shape == (4, 8, 3)
    assert env.latlong[0, 0].tolist() == [0.0, 0.0, 0.0] and env.latlong[1, 1, 2] == 2.0


def test_envmap_must_be_two_to_one(tmp_path):
    path = tmp_path / "square.exr"
    write_raw(path, np.ones((8, 8, 3), np.float32))
    with pytest.raises(InputError, match="is 8x8; a lat-long environment map is 2:1") as e:
        read_envmap(path, LEVEL_UP)
    assert_one_line_naming(e, path)


def test_envmap_must_be_hdr(tmp_path):
    path = tmp_path / "ldr.png"
    write_raw(path, np.zeros((8, 16, 3), np.uint8))
    with pytest.raises(InputError, match="uint8 image; an environment map must be HDR") as e:
        read_envmap(path, LEVEL_UP)
    assert_one_line_naming(e, path)


def test_envmap_with_nan_or_unreadable(tmp_path):
    bad = np.ones((4, 8, 3), np.float32)
    bad[1, 2] = np.inf
    write_raw(tmp_path / "inf.exr", bad)
    with pytest.raises(InputError, match="1 NaN/inf pixels"):
        read_envmap(tmp_path / "inf.exr", LEVEL_UP)
    (tmp_path / "junk.hdr").write_bytes(b"#?RADIANCE\n garbage")
    with pytest.raises(InputError, match="cannot read environment map") as e:
        read_envmap(tmp_path / "junk.hdr", LEVEL_UP)
    assert_one_line_naming(e, tmp_path / "junk.hdr")
    with pytest.raises(InputError, match="environment map not found"):
        read_envmap(tmp_path / "none.exr", LEVEL_UP)


# ---- estimate from the frame -----------------------------------------------------------


def test_estimate_of_a_uniform_frame_is_uniform():
    frame = np.full((36, 64, 3), (0.2, 0.3, 0.4), np.float32)
    env = estimate_envmap(frame, Intrinsics.from_fov(64, 36, 60.0), LEVEL_UP, height_px=16)
    assert env.latlong.shape == (16, 32, 3)
    np.testing.assert_allclose(env.latlong, np.broadcast_to([0.2, 0.3, 0.4], (16, 32, 3)), rtol=1e-5)


def test_estimate_puts_sky_up_and_ground_down():
    frame = np.empty((40, 60, 3), np.float32)
    frame[:20] = (0.1, 0.2, 0.9)  # sky in the upper rows
    frame[20:] = (0.3, 0.2, 0.05)  # ground in the lower rows
    env = estimate_envmap(frame, Intrinsics.from_fov(60, 40, 60.0), LEVEL_UP, height_px=32)
    zenith = env.radiance(np.array([0.0, -1.0, 0.0]))
    nadir = env.radiance(np.array([0.0, 1.0, 0.0]))
    behind_up = env.radiance(np.array([0.0, -0.7, -0.7]) / np.sqrt(0.98))
    np.testing.assert_allclose(zenith, (0.1, 0.2, 0.9), rtol=1e-3)
    np.testing.assert_allclose(nadir, (0.3, 0.2, 0.05), rtol=1e-3)
    np.testing.assert_allclose(behind_up, (0.1, 0.2, 0.9), rtol=1e-3)


def test_estimate_projects_the_frame_where_the_camera_sees_it():
    # a bright patch right of centre, above the horizon: the map's brightest texel must
    # be in that direction, a patch to the camera's right lands right of the centre column
    w, h = 96, 64
    k = Intrinsics.from_fov(w, h, 90.0)
    frame = np.full((h, w, 3), 0.05, np.float32)
    col, row = 72, 16
    frame[row - 3 : row + 3, col - 3 : col + 3] = 50.0
    env = estimate_envmap(frame, k, LEVEL_UP, height_px=64, blur_deg=1.0)
    lum = env.latlong.sum(axis=2)
    r, c = np.unravel_index(np.argmax(lum), lum.shape)
    got = env.uv_to_directions(np.array(c + 0.5), np.array(r + 0.5))
    ray = np.array([(col - k.cx) / k.fx, (row - k.cy) / k.fy, 1.0])
    ray /= np.linalg.norm(ray)
    angle_deg = np.degrees(np.arccos(np.clip(got @ ray, -1, 1)))
    assert angle_deg < 4.0, angle_deg  # within a texel (2.8°) plus the patch size
    assert c > env.latlong.shape[1] // 2 and r < env.latlong.shape[0] // 2
    # energy check: the patch is not smeared over the whole sphere
    assert lum[r, c] > 20 * np.median(lum)


def test_estimate_follows_the_camera_pitch():
    # a camera pitched down 60° sees mostly ground; its top rows are still the "sky" fill
    frame = np.empty((40, 60, 3), np.float32)
    frame[:10] = 1.0
    frame[10:] = 0.1
    up = up_from_pitch(60.0)
    env = estimate_envmap(frame, Intrinsics.from_fov(60, 40, 60.0), up, height_px=32)
    zenith = env.radiance(up)
    nadir = env.radiance(-up)
    assert zenith.mean() > 0.9 and nadir.mean() < 0.2


def test_estimate_is_finite_with_bad_pixels():
    frame = np.full((20, 30, 3), 0.5, np.float32)
    frame[3, 4] = np.nan
    frame[5, 6] = np.inf
    env = estimate_envmap(frame, Intrinsics.from_fov(30, 20), LEVEL_UP, height_px=8)
    assert np.isfinite(env.latlong).all()
