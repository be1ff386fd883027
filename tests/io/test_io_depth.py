"""Depth: EXR channel choice, 16-bit PNG and .npy with a scale, holes, radial depth."""

from __future__ import annotations

import numpy as np
import pytest
from io_helpers import assert_one_line_naming, write_raw

from compositor.errors import InputError, SettingsError
from compositor.io import mark_holes, read_depth
from compositor.scene.camera import Intrinsics


def _ramp(h=4, w=6, near=1.0, far=5.0):
    return np.linspace(near, far, h * w, dtype=np.float32).reshape(h, w)


@pytest.mark.parametrize(
    "channels, expected",
    [
        (["R", "G", "B", "Z"], "Z"),
        (["R", "G", "B", "A", "depth.Z"], "depth.Z"),
        (["R", "G", "B"], "R"),
        (["Y"], "Y"),
        (["A", "depth.Z", "Z"], "Z"),
    ],
)
def test_exr_channel_is_found_by_name(tmp_path, channels, expected):
    planes = np.stack([np.full((4, 6), 100.0 + i, np.float32) for i in range(len(channels))], 2)
    z = _ramp()
    planes[:, :, channels.index(expected)] = z
    path = tmp_path / "d.exr"
    write_raw(path, planes, channels=channels)
    depth = read_depth(path)
    assert depth.is_static and (depth.width, depth.height) == (6, 4)
    np.testing.assert_array_equal(depth.for_index(0), z)
    assert depth.for_index(57) is depth.for_index(0)  # static: any frame, cached


def test_exr_explicit_channel(tmp_path):
    path = tmp_path / "d.exr"
    planes = np.stack([np.full((4, 6), 3.0, np.float32), _ramp()], 2)
    write_raw(path, planes, channels=["Z", "P.z"])
    np.testing.assert_array_equal(read_depth(path, channel="P.z").for_index(0), _ramp())
    with pytest.raises(InputError, match=r"no channel 'nope'; it has Z, P.z") as e:
        read_depth(path, channel="nope")
    assert_one_line_naming(e, path)


def test_exr_without_a_depth_channel_lists_its_channels(tmp_path):
    path = tmp_path / "d.exr"
    write_raw(path, np.ones((4, 6, 2), np.float32), channels=["G", "A"])
    expected = r"looked for Z, depth.Z, R, Y.*it has G, A.*--depth-channel"
    with pytest.raises(InputError, match=expected) as e:
        read_depth(path)
    assert_one_line_naming(e, path)


def test_16_bit_png_with_scale(tmp_path):
    mm = np.array([[0, 1000, 2500], [65535, 500, 12]], np.uint16)
    path = tmp_path / "d.png"
    write_raw(path, mm)
    z = read_depth(path, scale=0.001, holes="sky").for_index(0)
    expected = mm.astype(np.float64) * 0.001
    np.testing.assert_allclose(z[0, 1:], expected[0, 1:], rtol=1e-6)
    np.testing.assert_allclose(z[1], expected[1], rtol=1e-6)
    assert np.isnan(z[0, 0])  # 0 = no depth


def test_png_without_scale_is_an_error(tmp_path):
    path = tmp_path / "d.png"
    write_raw(path, np.full((2, 2), 1000, np.uint16))
    with pytest.raises(InputError, match="16-bit depth image needs --depth-scale") as e:
        read_depth(path)
    assert_one_line_naming(e, path)


def test_colour_png_depth_is_refused_unless_grey(tmp_path):
    grey = np.repeat(np.full((2, 2, 1), 700, np.uint16), 3, axis=2)
    write_raw(tmp_path / "grey.png", grey)
    np.testing.assert_allclose(read_depth(tmp_path / "grey.png", scale=0.01).for_index(0), 7.0)
    colour = grey.copy()
    colour[0, 0, 1] = 5
    write_raw(tmp_path / "colour.png", colour)
    with pytest.raises(InputError, match="different channels"):
        read_depth(tmp_path / "colour.png", scale=0.01)


def test_npy_float_in_metres_and_integer_with_scale(tmp_path):
    np.save(tmp_path / "f.npy", _ramp())
    np.testing.assert_array_equal(read_depth(tmp_path / "f.npy").for_index(0), _ramp())
    np.testing.assert_allclose(read_depth(tmp_path / "f.npy", scale=2.0).for_index(0), 2 * _ramp())
    np.save(tmp_path / "i.npy", np.full((3, 3), 1500, np.int32))
    with pytest.raises(InputError, match="needs --depth-scale"):
        read_depth(tmp_path / "i.npy")
    np.testing.assert_allclose(read_depth(tmp_path / "i.npy", scale=1e-3).for_index(0), 1.5)
    np.save(tmp_path / "bad.npy", np.zeros((2, 2, 3)))
    with pytest.raises(InputError, match="2-D numeric array") as e:
        read_depth(tmp_path / "bad.npy")
    assert_one_line_naming(e, tmp_path / "bad.npy")
    (tmp_path / "junk.npy").write_bytes(b"definitely not numpy")
    with pytest.raises(InputError, match="cannot read depth array"):
        read_depth(tmp_path / "junk.npy")


def test_holes_become_nan_and_are_counted(tmp_path):
    z = _ramp()
    z[0, 0], z[0, 1], z[0, 2], z[0, 3], z[0, 4] = np.nan, np.inf, -np.inf, 0.0, -3.0
    z[1, 0] = 2.0e4  # beyond the far limit: sky
    path = tmp_path / "holes.exr"
    write_raw(path, z, channels=["Z"])
    depth = read_depth(path, holes="sky")  # holes kept as "no surface" (filling: test_io_depth_kinds)
    out = depth.for_index(0)
    assert np.isnan(out[0, :5]).all() and np.isnan(out[1, 0])
    assert np.isfinite(out).sum() == z.size - 6
    assert depth.hole_fraction(0) == pytest.approx(6 / z.size)
    assert not out.flags.writeable
    near = read_depth(path, far_m=3.0, holes="sky").for_index(0)
    assert np.all(np.isnan(near) | (near < 3.0))


def test_depth_with_nothing_left_is_an_error(tmp_path):
    path = tmp_path / "void.exr"
    z = np.full((4, 6), np.nan, np.float32)
    z[0, :3] = -1.0
    z[1, :3] = np.inf
    write_raw(path, z, channels=["Z"])
    with pytest.raises(InputError, match="no valid depth") as e:
        read_depth(path)
    assert_one_line_naming(e, path)


def test_mark_holes_is_pure():
    z = np.array([[1.0, np.nan], [-1.0, 3.0]])
    out = mark_holes(z, far_m=2.0)
    assert out.dtype == np.float32 and np.isnan(out).sum() == 3
    assert np.isnan(z).sum() == 1  # input untouched


def test_radial_distance_is_converted_to_planar_z(tmp_path):
    # a fronto-parallel wall at z = 2 m seen through a 90° camera: distance = z |K^-1 p|
    k = Intrinsics.from_fov(8, 6, 90.0)
    rays = k.rays()
    distance = (2.0 * np.linalg.norm(rays, axis=2)).astype(np.float32)
    path = tmp_path / "radial.exr"
    write_raw(path, distance, channels=["Z"])
    z = read_depth(path, kind="radial", intrinsics=k).for_index(0)
    np.testing.assert_allclose(z, 2.0, rtol=1e-6)
    assert distance.max() > 2.5  # the corners really are farther along the ray
    # intrinsics given at another resolution are scaled to the depth's
    z2 = read_depth(path, kind="radial", intrinsics=k.scaled(16, 12)).for_index(0)
    np.testing.assert_allclose(z2, 2.0, rtol=1e-6)
    planar = read_depth(path).for_index(0)
    assert np.abs(planar - 2.0).max() > 0.5


def test_radial_needs_intrinsics_and_kind_is_checked(tmp_path):
    path = tmp_path / "d.exr"
    write_raw(path, _ramp(), channels=["Z"])
    with pytest.raises(SettingsError, match="needs the camera intrinsics"):
        read_depth(path, kind="radial")
    with pytest.raises(SettingsError, match="--depth-kind"):
        read_depth(path, kind="inverse")
    with pytest.raises(SettingsError, match="--depth-scale"):
        read_depth(path, scale=-1)


def test_per_frame_depth_sequence(tmp_path):
    for n in (11, 12, 13):
        write_raw(tmp_path / f"z.{n:04d}.exr", np.full((2, 3), float(n), np.float32), channels=["Z"])
    depth = read_depth(tmp_path / "z.####.exr")
    assert not depth.is_static and depth.n_frames == 3 and depth.frame_numbers == [11, 12, 13]
    for i in range(3):
        np.testing.assert_array_equal(depth.for_index(i), 11.0 + i)
    with pytest.raises(InputError, match="has 3 frames; frame index 3 is needed"):
        depth.for_index(3)


def test_depth_sequence_errors_name_the_file(tmp_path):
    write_raw(tmp_path / "z.0001.exr", np.ones((2, 3), np.float32), channels=["Z"])
    write_raw(tmp_path / "z.0002.exr", np.ones((3, 3), np.float32), channels=["Z"])
    write_raw(tmp_path / "z.0004.exr", np.ones((2, 3), np.float32), channels=["Z"])
    with pytest.raises(InputError, match="gaps: frames 3 are missing"):
        read_depth(tmp_path / "z.####.exr")
    (tmp_path / "z.0004.exr").unlink()
    depth = read_depth(tmp_path / "z.####.exr")
    with pytest.raises(InputError, match="3x3 but the first depth frame is 3x2") as e:
        depth.for_index(1)
    assert_one_line_naming(e, tmp_path / "z.0002.exr")


def test_missing_and_empty_depth(tmp_path):
    with pytest.raises(InputError, match="depth not found") as e:
        read_depth(tmp_path / "none.exr")
    assert_one_line_naming(e, tmp_path / "none.exr")
    (tmp_path / "empty.exr").write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        read_depth(tmp_path / "empty.exr")
    with pytest.raises(InputError, match="no files match"):
        read_depth(tmp_path / "none.####.exr")


def test_resize_to_uses_nearest_pixel_and_keeps_edges_and_holes(tmp_path):
    z = np.full((4, 6), 1.0, np.float32)
    z[:, 3:] = 30.0  # a wall at 1 m on the left, 30 m on the right
    z[0, 0] = np.nan
    path = tmp_path / "d.exr"
    write_raw(path, z, channels=["Z"])
    depth = read_depth(path, resize_to=(12, 8), holes="sky")
    out = depth.for_index(0)
    assert (depth.width, depth.height) == (12, 8) and out.shape == (8, 12)
    assert set(np.unique(out[np.isfinite(out)])) == {1.0, 30.0}  # no blended 15.5 m surface
    assert np.isnan(out[:2, :2]).all() and np.isfinite(out).sum() == 96 - 4
    np.testing.assert_array_equal(out[:, 6:], 30.0)
    with pytest.raises(SettingsError, match="resize"):
        read_depth(path, resize_to=(0, 8))
