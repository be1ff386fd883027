"""Real depth (issue 16): holes filled occlusion-aware, the sky from the material map,
inverse depth, disparity, and the errors of each."""

from __future__ import annotations

import numpy as np
import pytest
from io_helpers import assert_one_line_naming, write_raw

from compositor.errors import InputError, SettingsError
from compositor.io import (
    disparity_to_planar,
    fill_depth_holes,
    read_depth,
)
from compositor.scene.camera import Intrinsics
from compositor.scene.materials import load_material_map
from compositor.settings import RenderJob


def _ground_plane(h, w, focal_px, height_m=1.5):
    """Planar z of a level ground plane ``height_m`` below a pinhole camera (y down):
    z = height f / (y - cy) at each pixel centre, NaN above the horizon."""
    y = np.arange(h) + 0.5 - h / 2.0
    with np.errstate(divide="ignore"):
        z = np.where(y > 0, height_m * focal_px / y, np.nan)
    return np.repeat(z[:, None], w, axis=1)


def _occlusion_scene():
    """A post at 2 m (columns 20-29) in front of a wall at 20 m, 40 x 60 px."""
    z = np.full((40, 60), 20.0)
    z[:, 20:30] = 2.0
    return z


# ---------------------------------------------------------------- filling


def test_a_hole_at_an_occlusion_edge_takes_the_background():
    truth = _occlusion_scene()
    holes = np.zeros(truth.shape, bool)
    holes[:, 14:20] = True  # the strip left of the post that a stereo pair's right view cannot see
    holes[5:9, 20:30] = True  # a gap across the post's width: the post continues through it
    filled = fill_depth_holes(np.where(holes, np.nan, truth), holes)
    np.testing.assert_array_equal(filled[:, 14:20], 20.0)  # the wall, not a fattened post
    np.testing.assert_array_equal(filled[5:9, 20:30], 2.0)
    # the companion: a nearest-pixel fill (what an unaware inpainting does at an edge) grows
    # the post into the strip, and the first assertion would catch it
    from scipy import ndimage

    rows, cols = ndimage.distance_transform_edt(holes, return_distances=False, return_indices=True)
    nearest = truth[rows, cols]
    assert (nearest[:, 17:20] == 2.0).all()


def test_a_band_along_a_horizontal_edge_takes_the_background_too():
    z = np.full((30, 30), 50.0)
    z[12:, 5:25] = 4.0  # a box whose top edge is at row 12
    holes = np.zeros(z.shape, bool)
    holes[9:12, 5:25] = True  # missing depth just above its top edge
    filled = fill_depth_holes(np.where(holes, np.nan, z), holes)
    np.testing.assert_array_equal(filled[9:12, 5:25], 50.0)


def test_holes_in_a_plane_are_filled_on_the_plane():
    """1/z is affine in the pixel coordinates of a plane, so linear interpolation in inverse
    depth is exact: float32 rounding only (rtol 1e-5)."""
    k = Intrinsics.from_fov(80, 60, 60.0)
    truth = _ground_plane(60, 80, k.fx)
    rng = np.random.default_rng(3)
    holes = np.zeros(truth.shape, bool)
    # inside the image and below the plane's last 4 rows before the horizon, where
    # neighbouring depths jump by more than DEPTH_EDGE_RELATIVE_JUMP (scene.geometry): one-sided
    # extensions are constant, tested with the border strip below
    holes[35:58, 1:79] = rng.random((23, 78)) < 0.2
    holes[40:46, 10:30] = True  # and a larger blob, across which the depth changes by 70 %
    sky = ~np.isfinite(truth)
    filled = fill_depth_holes(np.where(holes, np.nan, truth), holes, sky=sky)
    np.testing.assert_allclose(filled[holes], truth[holes], rtol=1e-5)
    assert np.isnan(filled[sky]).all()


def test_a_missing_border_strip_extends_the_surface_next_to_it():
    k = Intrinsics.from_fov(80, 60, 60.0)
    truth = _ground_plane(60, 80, k.fx)
    truth[:30] = 35.0  # a wall above the horizon
    holes = np.zeros(truth.shape, bool)
    holes[:, :12] = True  # no stereo match at the left border
    filled = fill_depth_holes(np.where(holes, np.nan, truth), holes)
    np.testing.assert_allclose(filled, truth, rtol=1e-6)


def test_sparse_depth_fills_the_street_and_keeps_most_of_the_post():
    """LiDAR-like depth: 20 % of the pixels of a street (ground, a wall at 40 m, a post at 4 m).
    Measured when written: 6 of the ~177,600 street pixels and 544 of the ~6,700 post pixels
    off by more than 25 % (the post's edges go to the background, the documented rule); the
    bounds leave room for a different sampling, not for the first version of the fill, whose
    trends came from adjacent pixels only (312
    street pixels) or the edges."""
    h, w = 360, 640
    k = Intrinsics.from_focal(w, h, 554.0)
    truth = _ground_plane(h, w, k.fx)
    truth[:200] = np.where(np.isnan(truth[:200]), 40.0, np.minimum(truth[:200], 40.0))
    post = np.zeros(truth.shape, bool)
    post[150:, 300:340] = True
    truth[post] = 4.0
    holes = np.random.default_rng(0).random(truth.shape) > 0.2
    filled = fill_depth_holes(np.where(holes, np.nan, truth), holes)
    off = np.abs(filled - truth) > 0.25 * truth
    assert (off & holes & ~post).sum() <= 60
    assert (off & holes & post).sum() <= 0.15 * (holes & post).sum()


def test_the_sky_is_never_filled_nor_filled_from():
    z = np.full((20, 20), 30.0)
    z[:8] = 5.0  # garbage the stereo matcher found in the sky (finite, near)
    sky = np.zeros(z.shape, bool)
    sky[:8] = True
    holes = np.zeros(z.shape, bool)
    holes[8:11, 3:17] = True  # a hole against the sky: only the wall below may fill it
    filled = fill_depth_holes(np.where(holes, np.nan, z), holes, sky=sky)
    np.testing.assert_array_equal(filled[holes], 30.0)
    np.testing.assert_array_equal(filled[sky], 5.0)  # returned as given (the caller makes it NaN)


def test_a_band_between_a_post_top_and_the_sky_is_the_wall_behind():
    z = np.full((30, 40), 60.0)
    z[:6] = np.nan  # sky
    z[12:, 10:30] = 3.0  # the post
    sky = np.zeros(z.shape, bool)
    sky[:6] = True
    holes = np.zeros(z.shape, bool)
    holes[6:12, 10:30] = True  # from the sky down to the post's top: its column sees only the post
    filled = fill_depth_holes(np.where(holes, np.nan, z), holes, sky=sky)
    np.testing.assert_array_equal(filled[holes], 60.0)


def test_filling_errors_without_a_surface():
    with pytest.raises(ValueError, match="no pixel with depth"):
        fill_depth_holes(np.full((3, 3), np.nan), np.ones((3, 3), bool))
    sky = np.ones((5, 5), bool)
    sky[2, 2] = False
    z = np.full((5, 5), np.nan)
    z[0, 0] = 3.0
    sky[0, 0] = False  # the one surface pixel, walled off from the hole by sky
    holes = np.zeros((5, 5), bool)
    holes[2, 2] = True
    with pytest.raises(ValueError, match="enclosed by sky"):
        fill_depth_holes(z, holes, sky=sky)


def test_read_depth_fills_by_default_and_marks_the_sky(tmp_path):
    truth = _occlusion_scene().astype(np.float32)
    z = truth.copy()
    z[:6] = np.inf  # the sky, as a CG render writes it
    z[:, 14:20] = np.nan
    z[30, 40] = 0.0
    z[31, 41] = -2.0
    path = tmp_path / "d.exr"
    write_raw(path, z, channels=["Z"])
    depth = read_depth(path)
    out = depth.for_index(0)
    assert np.isfinite(out).all()  # without a sky mask, holes and +inf are all unknown depth
    c = depth.hole_counts(0)
    assert (c.filled, c.sky, c.unfilled) == (6 * 60 + 34 * 6 + 2, 0, 0)
    assert "no pixel is sky" in depth.notice(0) and f"{c.filled} pixels" in depth.notice(0)
    sky = np.zeros(z.shape, bool)
    sky[:6] = True
    depth.set_sky(sky, "mask.png")
    out = depth.for_index(0)
    assert np.isnan(out[:6]).all() and np.isfinite(out[6:]).all()
    np.testing.assert_array_equal(out[6:, 14:20], 20.0)
    np.testing.assert_array_equal(out[6:], np.where(truth[6:] == 2.0, 2.0, 20.0))
    c = depth.hole_counts(0)
    assert (c.filled, c.sky) == (34 * 6 + 2, 360)
    assert depth.hole_fraction(0) == pytest.approx(360 / z.size)
    assert f"{34 * 6 + 2} pixels (" in depth.notice(0) and "360 pixels" in depth.notice(0)
    assert "mask.png" in depth.notice(0) and not out.flags.writeable


def test_holes_sky_and_holes_error(tmp_path):
    z = np.full((10, 12), 7.0, np.float32)
    z[2:4, 2:5] = np.nan
    path = tmp_path / "d.exr"
    write_raw(path, z, channels=["Z"])
    sky_mode = read_depth(path, holes="sky")
    assert np.isnan(sky_mode.for_index(0)).sum() == 6
    assert "5.0 % of the pixels have no surface" in sky_mode.notice(0)
    strict = read_depth(path, holes="error")
    with pytest.raises(InputError, match=r"6 pixels \(5.0 %\) have no depth.*--holes") as e:
        strict.for_index(0)
    assert_one_line_naming(e, path)
    sky = np.zeros(z.shape, bool)
    sky[2:4, 2:5] = True  # where the mask says sky, a hole is no error
    strict.set_sky(sky)
    assert np.isnan(strict.for_index(0)).sum() == 6
    with pytest.raises(SettingsError, match="--holes must be one of fill, sky, error"):
        read_depth(path, holes="guess")


# ---------------------------------------------------------------- kinds


def test_inverse_depth_with_a_range_is_affine_in_inverse_depth(tmp_path):
    truth = np.linspace(2.0, 50.0, 12 * 16).reshape(12, 16)
    values = 3.7 / truth + 0.25  # what an estimator gives: 1/z up to scale and shift
    values[5, 5] = np.nan  # a hole (not an extreme)
    np.save(tmp_path / "inv.npy", values.astype(np.float32))
    depth = read_depth(tmp_path / "inv.npy", kind="inverse", depth_range=(2.0, 50.0), holes="sky")
    z = depth.for_index(0)
    # float32 storage of the inverse values: relative error ~1e-6 of 1/z, amplified by the
    # range's (1/near) / (1/near - 1/far) ~ 1.04 at near and 25x at far: rtol 1e-4
    assert np.isnan(z[5, 5]) and np.isfinite(z).sum() == z.size - 1
    np.testing.assert_allclose(z[np.isfinite(z)], truth[np.isfinite(z)], rtol=1e-4)
    # the companion: metres read linearly between the extremes (a 'normalised depth') miss by far
    hi, lo = np.nanmax(values), np.nanmin(values)
    linear = 2.0 + (hi - values) / (hi - lo) * 48.0
    assert np.nanmax(np.abs(linear - truth) / truth) > 0.5


def test_inverse_depth_in_a_16_bit_png_with_a_range_needs_no_scale(tmp_path):
    truth = np.array([[1.0, 2.0, 4.0], [8.0, 16.0, 1.0]])
    codes = np.round((1.0 / truth - 1 / 16) / (1.0 - 1 / 16) * 65535).astype(np.uint16)
    write_raw(tmp_path / "inv.png", codes)
    z = read_depth(tmp_path / "inv.png", kind="inverse", depth_range=(1.0, 16.0)).for_index(0)
    np.testing.assert_allclose(z, truth, rtol=2e-4)  # 16-bit quantisation of 1/z


def test_inverse_depth_with_scale_and_shift(tmp_path):
    truth = np.linspace(1.0, 9.0, 20).reshape(4, 5)
    values = (1.0 / truth - 0.05) / 0.5  # 1/z = 0.5 v + 0.05
    write_raw(tmp_path / "inv.exr", values.astype(np.float32), channels=["Y"])
    z = read_depth(tmp_path / "inv.exr", kind="inverse", scale=0.5, shift_per_m=0.05).for_index(0)
    np.testing.assert_allclose(z, truth, rtol=1e-5)


def test_disparity_is_f_b_over_d_at_the_maps_resolution(tmp_path):
    k = Intrinsics.from_focal(64, 48, 720.0)
    truth = np.linspace(3.0, 30.0, 24 * 32).reshape(24, 32)
    # a half-resolution disparity map: its pixels and its focal length are half the video's
    disparity = 360.0 * 0.54 / truth
    codes = np.round(disparity * 256).astype(np.uint16)  # KITTI's PNG: pixels x 256
    codes[3, 4] = 0  # KITTI: 0 = no measurement
    write_raw(tmp_path / "disp.png", codes)
    depth = read_depth(
        tmp_path / "disp.png",
        kind="disparity",
        scale=1 / 256,
        baseline_m=0.54,
        intrinsics=k,
        resize_to=(64, 48),
        holes="sky",
    )
    z = depth.for_index(0)
    expected = np.repeat(np.repeat(truth, 2, 0), 2, 1)
    ok = np.isfinite(z)
    assert (~ok).sum() == 4  # the one missing disparity, at 2x2 output pixels
    # 1/256 px quantisation of disparities of 6.5..65 px: relative error <= 0.5/256/6.5 = 3e-4
    np.testing.assert_allclose(z[ok], expected[ok], rtol=4e-4)
    np.testing.assert_allclose(
        disparity_to_planar(np.array([10.0, 0.0, -1.0]), 0.5, 100.0), [5.0, np.nan, np.nan]
    )
    with pytest.raises(
        InputError, match=r"16-bit disparity image needs --depth-scale \(pixels per unit"
    ) as e:
        read_depth(tmp_path / "disp.png", kind="disparity", baseline_m=0.54, intrinsics=k)
    assert_one_line_naming(e, tmp_path / "disp.png")


def test_a_map_that_does_not_fit_its_kind_is_one_line_naming_it(tmp_path):
    np.save(tmp_path / "flat.npy", np.full((4, 4), 0.3, np.float32))
    with pytest.raises(InputError, match="single value.*--depth-range needs an inverse-depth map") as e:
        read_depth(tmp_path / "flat.npy", kind="inverse", depth_range=(1.0, 10.0)).for_index(0)
    assert_one_line_naming(e, tmp_path / "flat.npy")
    np.save(tmp_path / "neg.npy", np.full((4, 4), -2.0, np.float32))
    with pytest.raises(InputError, match="no valid depth.*read as disparity") as e:
        read_depth(
            tmp_path / "neg.npy", kind="disparity", baseline_m=0.1, intrinsics=Intrinsics.from_fov(4, 4)
        )
    assert_one_line_naming(e, tmp_path / "neg.npy")


@pytest.mark.parametrize(
    "settings, message",
    [
        (dict(depth_kind="inverse"), "--depth-kind inverse needs --depth-range NEAR,FAR"),
        (dict(depth_kind="inverse", depth_range=(1.0, 9.0), depth_scale=2.0), "not both"),
        (dict(depth_kind="inverse", depth_shift=0.1), "needs --depth-range"),
        (dict(depth_kind="inverse", depth_scale=1.0, depth_shift=float("nan")), "--depth-shift"),
        (dict(depth_kind="inverse", depth_range=(9.0, 1.0)), "0 < NEAR < FAR"),
        (dict(depth_kind="inverse", depth_range=(0.0, 1.0)), "0 < NEAR < FAR"),
        (dict(depth_kind="planar", depth_range=(1.0, 9.0)), "--depth-range is for --depth-kind inverse"),
        (dict(depth_kind="planar", depth_shift=0.5), "--depth-shift is for --depth-kind inverse"),
        (dict(depth_kind="disparity", focal_px=700.0), "needs --baseline-m"),
        (dict(depth_kind="disparity", baseline_m=0.5), "needs --focal-px"),
        (dict(depth_kind="disparity", baseline_m=-0.5, focal_px=700.0), "--baseline-m must be > 0"),
        (dict(depth_kind="radial", baseline_m=0.5), "--baseline-m is for --depth-kind disparity"),
        (dict(holes="maybe"), "--holes must be one of fill, sky, error"),
        (dict(depth_kind="stereo"), "--depth-kind must be one of planar, radial, inverse, disparity"),
    ],
)
def test_each_kind_says_what_it_misses(settings, message):
    with pytest.raises(SettingsError, match=message):
        RenderJob(input="a.mp4", depth="d.exr", output="o.mp4", **settings)


def test_job_files_take_the_new_keys():
    job = RenderJob.from_dict(
        {
            "input": "a.mp4",
            "depth": "d.png",
            "output": "o.mp4",
            "depth-kind": "inverse",
            "depth_range": [0.5, 80],
        }
    )
    assert job.depth_range == (0.5, 80.0) and job.holes == "fill"
    assert RenderJob.from_dict(job.to_dict()) == job
    with pytest.raises(SettingsError, match="key 'depth_range' must be two numbers"):
        RenderJob.from_dict({"input": "a", "depth": "d", "output": "o", "depth_range": [1, 2, 3]})


# ---------------------------------------------------------------- the sky in the material map


def test_the_material_sky_marks_sky_labels(tmp_path):
    path = tmp_path / "map.toml"
    path.write_text(
        '[labels]\n0 = "sky"\n1 = "asphalt"\n2 = "none"\n[colors]\n"#87ceeb" = "sky"\n"#808080" = 1\n'
    )
    m = load_material_map(path)
    assert 0 in m.sky_labels and m.materials[0] is None and 2 not in m.sky_labels
    sky_colour_label = m.colors[(0x87, 0xCE, 0xEB)]
    assert sky_colour_label in m.sky_labels
    labels = np.array([[0, 1], [2, sky_colour_label]])
    np.testing.assert_array_equal(m.sky_mask(labels), [[True, False], [False, True]])
    path.write_text('[labels]\n0 = { material = "sky", velocity = [0, 0, 1] }\n')
    with pytest.raises(InputError, match="sky.*no surface and takes no edits") as e:
        load_material_map(path)
    assert_one_line_naming(e, path)
    path.write_text('[labels]\n0 = { blend = ["sky", "wood"] }\n')
    with pytest.raises(InputError, match='cannot include "none" or "sky"'):
        load_material_map(path)


def test_a_depth_with_nothing_but_sky_and_holes_is_an_error(tmp_path):
    z = np.full((6, 8), np.nan, np.float32)
    z[:3] = 9.0  # depth only where the mask says sky
    path = tmp_path / "d.exr"
    write_raw(path, z, channels=["Z"])
    depth = read_depth(path)
    sky = np.zeros(z.shape, bool)
    sky[:3] = True
    depth.set_sky(sky, "map.toml")
    with pytest.raises(InputError, match=r"has no valid depth outside the sky \(map.toml\)") as e:
        depth.for_index(0)
    assert_one_line_naming(e, path)
    with pytest.raises(SettingsError, match="sky mask is 3x3"):
        depth.set_sky(np.zeros((3, 3), bool))


def test_a_static_depth_with_a_static_sky_keeps_only_the_filled_map(tmp_path):
    # issue 17's peak memory: after the filled depth is made, the raw map is not kept beside it
    # (a render asks for nothing else); a new sky reads the file again and gives its own filling
    z = np.full((12, 16), 5.0, np.float32)
    z[4:6, 3:9] = np.nan
    path = tmp_path / "d.exr"
    write_raw(path, z, channels=["Z"])
    depth = read_depth(path)
    sky = np.zeros(z.shape, bool)
    sky[:2] = True
    depth.set_sky(sky, "mask.png")
    out = depth.for_index(0)
    assert depth._raw_cache == {}  # only the filled map is held
    assert np.isnan(out[:2]).all() and np.array_equal(out[2:], np.full((10, 16), 5.0, np.float32))
    other = np.zeros(z.shape, bool)
    other[4:6, 3:9] = True  # the holes are sky now: no filling
    depth.set_sky(other, "other.png")
    again = depth.for_index(0)
    assert np.isnan(again[4:6, 3:9]).all() and np.isfinite(again[:4]).all()
    # the companion: a per-frame sky (a mask sequence) keeps the raw map for the next frame's sky
    depth.set_sky(lambda index: sky, "m.####.png")
    depth.for_index(0)
    assert list(depth._raw_cache) == [0]
