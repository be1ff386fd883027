"""Camera track readers against hand-made files whose poses are known.

Every expected pose below is worked out by hand from the format's documented convention
(not by calling the reader's own helpers), so a wrong rotation order, a wrong axis flip or
a transposed USD matrix fails. Tolerance 1e-9 on poses: every value is a few products of
sines and cosines of whole degrees, exact to ~1e-15 in float64; no fit or BLAS reduction.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from compositor.errors import InputError, SettingsError
from compositor.scene.camera import up_from_pitch
from compositor.scene.tracks import read_camera_track

FORWARD, RIGHT, DOWN = np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])


def _axis(pose, v):
    return pose[:3, :3] @ v


def test_chan_pan_tilt_and_translation(tmp_path):
    chan = tmp_path / "cam.chan"
    chan.write_text(
        "# frame tx ty tz rx ry rz vfov\n"
        "1001 0 0 0 0 0 0 40\n"
        "1002 100 150 -200 0 90 0 40\n"  # centimetres; panned 90 degrees to the left
        "1003 0 0 0 30 0 0 40\n"  # tilted up 30 degrees
    )
    track = read_camera_track(chan, units_per_metre=100.0, image_size=(1920, 1080))
    assert list(track.frames) == [1001, 1002, 1003]
    # frame 1001: identity Nuke camera looks down world -z with +y up.
    p = track.world_from_camera[0]
    np.testing.assert_allclose(_axis(p, FORWARD), [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose(_axis(p, DOWN), [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(_axis(p, RIGHT), [1, 0, 0], atol=1e-9)
    # frame 1002: ry = +90 turns -z into -x; translation in metres.
    p = track.world_from_camera[1]
    np.testing.assert_allclose(_axis(p, FORWARD), [-1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(_axis(p, RIGHT), [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose(p[:3, 3], [1.0, 1.5, -2.0], atol=1e-9)
    # frame 1003: a camera tilted up by 30 degrees sees world up as --pitch -30 gives it.
    np.testing.assert_allclose(track.up_in_camera(1003), up_from_pitch(-30.0), atol=1e-9)
    # vfov 40 degrees over 1080 rows.
    np.testing.assert_allclose(track.focal_px, 540.0 / math.tan(math.radians(20.0)), rtol=1e-12)
    assert not track.is_static


def test_chan_rotation_order_is_zxy(tmp_path):
    # rz = 90 then rx = 90 (ZXY): the camera's right axis goes x -> y (roll) -> z (tilt).
    # Applied in the other order (X then Z) it would end on world +y.
    chan = tmp_path / "cam.chan"
    chan.write_text("1 0 0 0 90 0 90\n")
    pose = read_camera_track(chan).world_from_camera[0]
    np.testing.assert_allclose(_axis(pose, RIGHT), [0, 0, 1], atol=1e-9)


def test_pose_between_frames_is_interpolated(tmp_path):
    chan = tmp_path / "cam.chan"
    chan.write_text("1 0 0 0 0 0 0\n2 2 0 0 0 90 0\n")
    track = read_camera_track(chan)
    mid = track.pose(1.5)
    np.testing.assert_allclose(mid[:3, 3], [1, 0, 0], atol=1e-9)
    h = math.sqrt(0.5)
    np.testing.assert_allclose(_axis(mid, FORWARD), [-h, 0, -h], atol=1e-9)
    np.testing.assert_allclose(track.pose(0.0), track.world_from_camera[0])
    np.testing.assert_allclose(track.pose(7.0), track.world_from_camera[1])


def test_usd_camera_with_time_samples(tmp_path):
    from pxr import Gf, Usd, UsdGeom

    path = tmp_path / "cam.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)  # centimetres
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    cam = UsdGeom.Camera.Define(stage, "/shot/cam")
    translate = cam.AddTranslateOp()
    rotate = cam.AddRotateYOp()
    for t, (x, ry) in {1: (0.0, 0.0), 2: (250.0, 90.0)}.items():
        translate.Set(Gf.Vec3d(x, 0.0, 0.0), t)
        rotate.Set(ry, t)
    cam.GetFocalLengthAttr().Set(50.0)
    cam.GetHorizontalApertureAttr().Set(36.0)
    stage.Save()

    track = read_camera_track(path, image_size=(1920, 1080))
    assert list(track.frames) == [1, 2]
    np.testing.assert_allclose(track.world_up, [0, 1, 0])
    np.testing.assert_allclose(_axis(track.world_from_camera[0], FORWARD), [0, 0, -1], atol=1e-9)
    p = track.world_from_camera[1]
    np.testing.assert_allclose(p[:3, 3], [2.5, 0, 0], atol=1e-9)  # translate before rotate
    np.testing.assert_allclose(_axis(p, FORWARD), [-1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(track.focal_px, 1920 * 50.0 / 36.0, rtol=1e-12)


def test_json_and_csv_matrices_in_both_axis_conventions(tmp_path):
    # A camera 2 m up looking along world +x, level, world y-up; OpenCV axes:
    # x_cam (right) = world +z, y_cam (down) = world -y, z_cam (forward) = world +x.
    cv = np.array([[0, 0, 1, 0], [0, -1, 0, 2], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=float)
    gl = cv @ np.diag([1.0, -1.0, -1.0, 1.0])  # the same camera with OpenGL axes
    (tmp_path / "cv.json").write_text(json.dumps({"frames": {"5": cv.tolist()}, "focal_px": {"5": 900}}))
    (tmp_path / "gl.json").write_text(json.dumps({"camera_axes": "opengl", "frames": {"5": gl.tolist()}}))
    header = "frame," + ",".join(f"m{i}{j}" for i in range(4) for j in range(4))
    (tmp_path / "cv.csv").write_text(header + "\n5," + ",".join(str(v) for v in cv.ravel()) + "\n")
    for name in ("cv.json", "gl.json", "cv.csv"):
        track = read_camera_track(tmp_path / name)
        np.testing.assert_allclose(track.world_from_camera[0], cv, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(track.up_in_camera(5), [0, -1, 0], atol=1e-12)
    assert read_camera_track(tmp_path / "cv.json").focal_px[0] == 900.0
    assert read_camera_track(tmp_path / "cv.json").is_static


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("a.chan", "1 0 0 0 0 0\n", "expected 7 or 8 numbers"),
        ("a.chan", "1 0 0 x 0 0 0\n", "line 1: expected numbers"),
        ("a.chan", "2 0 0 0 0 0 0\n1 0 0 0 0 0 0\n2 0 0 0 0 0 0\n", "must increase"),
        ("a.json", '{"frames": {"1": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}', "not a rotation"),
        ("a.json", "{nope", "not valid JSON"),
        ("a.csv", "frame,m00\n1,1\n", "missing columns"),
        ("a.txt", "", "unknown camera track format"),
    ],
)
def test_bad_tracks_name_the_file_and_the_problem(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        read_camera_track(path)
    assert str(path) in str(info.value)


def test_units_per_metre_must_be_positive(tmp_path):
    (tmp_path / "a.chan").write_text("1 0 0 0 0 0 0\n")
    with pytest.raises(SettingsError, match="--units-per-metre"):
        read_camera_track(tmp_path / "a.chan", units_per_metre=0.0)
