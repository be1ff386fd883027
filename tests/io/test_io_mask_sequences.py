"""Mask sequences (``--mask 'm.####.png'``) and the per-frame sky of a depth (issue 19)."""

from __future__ import annotations

import numpy as np
import pytest
from io_helpers import assert_one_line_naming, write_raw

from compositor.errors import InputError, SettingsError
from compositor.io import open_mask, read_depth

H, W = 12, 16


def _labels(k: int) -> np.ndarray:
    """Frame k's labels: a band of label 1 whose top row is k (the mask moves frame to frame)."""
    a = np.zeros((H, W), np.uint8)
    a[k:, :] = 1
    a[:, : k + 1] = 2
    return a


def _sequence(folder, frames=(1, 2, 3), name="m.{:04d}.png", labels=_labels):
    for k in frames:
        write_raw(folder / name.format(k), labels(k))
    return folder


@pytest.mark.parametrize("pattern", ["m.####.png", "m.%04d.png"])
def test_frame_index_i_reads_the_i_th_file(tmp_path, pattern):
    _sequence(tmp_path, frames=(7, 8, 9))  # numbering of its own: file i goes with frame index i
    mask = open_mask(str(tmp_path / pattern))
    assert not mask.is_static and mask.n_frames == 3 and mask.frame_numbers == [7, 8, 9]
    assert (mask.width, mask.height) == (W, H)
    for i, k in enumerate((7, 8, 9)):
        labels = mask.for_index(i)
        assert labels.dtype == np.int32 and not labels.flags.writeable
        np.testing.assert_array_equal(labels, _labels(k))
        assert mask.file_of(i) == str(tmp_path / f"m.{k:04d}.png")
    with pytest.raises(InputError, match="the mask sequence has 3 frames; frame index 3 is needed") as e:
        mask.for_index(3)
    assert_one_line_naming(e, tmp_path / pattern)


def test_one_image_is_every_frame(tmp_path):
    write_raw(tmp_path / "m.png", _labels(4))
    mask = open_mask(tmp_path / "m.png")
    assert mask.is_static and mask.n_frames == 1 and mask.frame_numbers is None
    assert mask.for_index(0) is mask.for_index(57)


def test_equal_neighbouring_frames_share_one_array(tmp_path):
    _sequence(tmp_path, frames=(1, 2, 3), labels=lambda k: _labels(5 if k < 3 else 6))
    mask = open_mask(str(tmp_path / "m.####.png"))
    a, b, c = (mask.for_index(i) for i in range(3))
    assert a is b  # the same labels: the same object, so the scene geometry is reused
    assert c is not b and not np.array_equal(b, c)


def test_a_frame_of_another_size_is_refused_when_opening(tmp_path):
    _sequence(tmp_path, frames=(1, 2, 4))
    write_raw(tmp_path / "m.0003.png", np.zeros((H, W + 1), np.uint8))
    with pytest.raises(InputError, match=f"is {W + 1}x{H} but the first mask frame is {W}x{H}") as e:
        open_mask(str(tmp_path / "m.####.png"))
    assert_one_line_naming(e, tmp_path / "m.0003.png")
    with pytest.raises(InputError, match=f"is {W}x{H} but the video is 32x24") as e:
        open_mask(str(tmp_path / "m.####.png"), size=(32, 24))
    assert_one_line_naming(e, tmp_path / "m.0001.png")


def test_a_lossy_frame_and_a_gap_are_refused(tmp_path):
    _sequence(tmp_path, frames=(1, 2))
    write_raw(tmp_path / "j.0001.jpg", _labels(1))
    with pytest.raises(InputError, match="lossy JPEG") as e:
        open_mask(str(tmp_path / "j.####.jpg"))
    assert_one_line_naming(e, tmp_path / "j.0001.jpg")
    write_raw(tmp_path / "m.0004.png", _labels(4))
    with pytest.raises(InputError, match="gaps: frames 3 are missing"):
        open_mask(str(tmp_path / "m.####.png"))


def test_the_decoder_checks_every_frame_naming_its_file(tmp_path):
    _sequence(tmp_path, frames=(1, 2, 3))

    def decode(path):
        from compositor.io import read_mask_labels

        labels = read_mask_labels(path)
        if labels.max() > 1 and path.endswith("3.png"):
            raise InputError(path, "labels 2 are not in the material map")
        return labels

    mask = open_mask(str(tmp_path / "m.####.png"), decode=decode)
    mask.for_index(1)
    with pytest.raises(InputError, match="labels 2") as e:
        mask.for_index(2)
    assert_one_line_naming(e, tmp_path / "m.0003.png")


def _depth_with_holes(path):
    z = np.full((H, W), 5.0, np.float32)
    z[:, 8:10] = np.nan  # a hole the fill closes wherever it is not sky
    write_raw(path, z, channels=["Z"])
    return z


def test_a_per_frame_sky_is_each_frames_sky(tmp_path):
    _depth_with_holes(tmp_path / "d.exr")
    depth = read_depth(tmp_path / "d.exr")  # one depth (static camera), a sky per frame
    skies = {i: np.arange(H)[:, None] < np.full((H, W), i + 2) for i in range(3)}
    depth.set_sky(lambda index: skies[index], "m.####.png")
    for i in (0, 1, 2, 1):
        z = depth.for_index(i)
        np.testing.assert_array_equal(np.isnan(z), skies[i])  # the hole is filled elsewhere
        np.testing.assert_array_equal(z[~skies[i]], 5.0)
        c = depth.hole_counts(i)
        assert c.sky == (i + 2) * W and c.filled == 2 * (H - i - 2)
    assert "m.####.png" in depth.notice(0) and f"{2 * W} pixels of sky" in depth.notice(0)


def test_a_depth_sequence_takes_the_sky_of_the_same_frame(tmp_path):
    for k in (1, 2):
        z = _depth_with_holes(tmp_path / f"d.{k:04d}.exr")
    depth = read_depth(str(tmp_path / "d.####.exr"))
    top = np.zeros((H, W), bool)
    top[:3] = True
    depth.set_sky(lambda index: top if index == 0 else None)
    assert np.isnan(depth.for_index(0)).sum() == 3 * W
    assert np.isfinite(depth.for_index(1)).all()  # frame 1 has no sky: its holes are filled
    np.testing.assert_array_equal(depth.for_index(1), np.where(np.isnan(z), 5.0, z))
    depth.set_sky(lambda index: np.zeros((3, 3), bool))
    with pytest.raises(SettingsError, match="the sky mask is 3x3, the depth 16x12"):
        depth.for_index(0)
