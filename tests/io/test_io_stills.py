"""Stills: read/write through OpenImageIO, EXR layers with Nuke names, masks, transfer curves."""

from __future__ import annotations

import os

import numpy as np
import pytest
from io_helpers import assert_one_line_naming, read_raw, write_raw

from compositor.errors import InputError, SettingsError
from compositor.io import (
    image_info,
    linear_to_rec709,
    linear_to_srgb,
    read_image,
    read_image_raw,
    read_mask_labels,
    read_mask_rgb,
    rec709_to_linear,
    srgb_to_linear,
    write_exr_layers,
    write_image,
)
from compositor.io._transfer import decode_integers, encode_integers

# ---- transfer functions ---------------------------------------------------------------


def test_srgb_reference_values():
    # IEC 61966-2-1: code 0.5 -> 0.2140 linear; 0.04045 is the breakpoint (-> 0.0031308)
    assert float(srgb_to_linear(np.float32(0.5))) == pytest.approx(0.21404, abs=1e-5)
    assert float(srgb_to_linear(np.float64(0.04045))) == pytest.approx(0.0031308, rel=1e-4)
    assert float(linear_to_srgb(np.float32(0.18))) == pytest.approx(0.46135, abs=1e-4)
    assert float(srgb_to_linear(np.float32(1.0))) == pytest.approx(1.0, abs=1e-6)


def test_rec709_reference_values():
    # BT.709: L = 0.018 -> V = 0.081; L = 1 -> 1; L = 0.18 -> 0.4088 (unrounded constants)
    assert float(linear_to_rec709(np.float64(0.018))) == pytest.approx(0.081, abs=1e-6)
    assert float(linear_to_rec709(np.float64(1.0))) == pytest.approx(1.0, abs=1e-9)
    assert float(linear_to_rec709(np.float64(0.18))) == pytest.approx(0.40885, abs=1e-4)


@pytest.mark.parametrize(
    "to_linear, from_linear",
    [(srgb_to_linear, linear_to_srgb), (rec709_to_linear, linear_to_rec709)],
)
def test_curves_invert_each_other_and_mirror_negatives(to_linear, from_linear):
    x = np.linspace(-0.2, 1.5, 4001)
    np.testing.assert_allclose(to_linear(from_linear(x)), x, atol=1e-12)
    np.testing.assert_allclose(from_linear(-x), -from_linear(x))
    assert np.all(np.diff(to_linear(np.linspace(0, 1, 1001))) > 0)  # monotonic


def test_lookup_tables_are_the_curve_and_every_code_roundtrips():
    for dtype in (np.uint8, np.uint16):
        top = np.iinfo(dtype).max
        codes = np.arange(top + 1, dtype=dtype)
        for transfer in ("srgb", "rec709", "linear"):
            linear = decode_integers(codes, transfer)
            np.testing.assert_array_equal(encode_integers(linear, transfer, dtype), codes)
        np.testing.assert_allclose(
            decode_integers(codes, "srgb"), srgb_to_linear(codes / top), rtol=1e-6, atol=1e-9
        )


def test_encoding_clips_and_survives_nan():
    out = encode_integers(np.array([np.nan, -1.0, 2.0, np.inf]), "srgb", np.uint8)
    np.testing.assert_array_equal(out, [0, 0, 255, 255])


# ---- read / write ---------------------------------------------------------------------


def test_write_image_is_atomic_and_reads_back(tmp_path):
    rgb = np.random.default_rng(1).random((3, 5, 3)).astype(np.float32)
    write_image(tmp_path / "a.exr", rgb)
    assert os.listdir(tmp_path) == ["a.exr"]
    np.testing.assert_array_equal(read_image(tmp_path / "a.exr"), rgb)
    info = image_info(tmp_path / "a.exr")
    assert (info.width, info.height, info.channels, info.pixel_type) == (5, 3, ("R", "G", "B"), "float")


def test_write_image_types_and_channels(tmp_path):
    u16 = np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000
    write_image(tmp_path / "m.png", u16)
    raw = read_image_raw(tmp_path / "m.png")
    assert raw.dtype == np.uint16 and raw.shape == (3, 4, 1)
    np.testing.assert_array_equal(raw[..., 0], u16)
    write_image(tmp_path / "h.exr", np.ones((2, 2), np.float16), channels=["depth.Z"])
    raw, names, ptype = read_raw(tmp_path / "h.exr")
    assert names == ("depth.Z",) and ptype == "half"
    write_image(tmp_path / "f.png", np.full((2, 2, 3), 0.5, np.float32))
    assert read_image_raw(tmp_path / "f.png").dtype == np.uint16  # float -> 16-bit PNG
    with pytest.raises(SettingsError, match="cannot store"):
        write_image(tmp_path / "x.jpg", np.zeros((2, 2, 3), np.float32), dtype="float")
    with pytest.raises(SettingsError, match="no image writer"):
        write_image(tmp_path / "x.unknownext", np.zeros((2, 2, 3), np.float32))
    labels = np.array([[0, 3], [70000 - 69999, 7]], np.int64)
    write_image(tmp_path / "labels.png", labels)
    np.testing.assert_array_equal(read_mask_labels(tmp_path / "labels.png"), labels)


def test_rgba_is_stored_as_given(tmp_path):
    rgba = np.array([[[200, 100, 50, 128], [10, 20, 30, 0]]], np.uint8)
    write_image(tmp_path / "a.png", rgba)
    np.testing.assert_array_equal(read_raw(tmp_path / "a.png")[0], rgba)
    np.testing.assert_array_equal(read_image_raw(tmp_path / "a.png"), rgba)


def test_read_image_channels_and_transfer(tmp_path):
    write_raw(
        tmp_path / "c.exr",
        np.dstack([np.full((2, 2), v, np.float32) for v in (1, 2, 3)]),
        channels=["R", "G", "B"],
    )
    np.testing.assert_array_equal(read_image(tmp_path / "c.exr", channels=["B", "R"])[0, 0], [3, 1])
    with pytest.raises(InputError, match="no channel 'Z'; it has R, G, B"):
        read_image(tmp_path / "c.exr", channels=["Z"])
    write_raw(tmp_path / "c.png", np.full((2, 2, 3), 128, np.uint8))
    np.testing.assert_allclose(read_image(tmp_path / "c.png"), 128 / 255, rtol=1e-6)
    np.testing.assert_allclose(
        read_image(tmp_path / "c.png", transfer="srgb"), srgb_to_linear(np.float32(128 / 255)), rtol=1e-6
    )


def test_failed_write_leaves_nothing_and_names_the_file(tmp_path):
    target = tmp_path / "missing_folder" / "x.exr"
    with pytest.raises(InputError, match="cannot write") as e:
        write_image(target, np.zeros((2, 2, 3), np.float32))
    assert_one_line_naming(e, target)
    assert os.listdir(tmp_path) == []


def test_exr_layers_have_nuke_channel_names(tmp_path):
    h, w = 3, 4
    rng = np.random.default_rng(2)
    rain = rng.random((h, w, 4)).astype(np.float32)
    beauty = rng.random((h, w, 3)).astype(np.float32)
    depth = rng.random((h, w)).astype(np.float32) * 10
    write_exr_layers(tmp_path / "aov.exr", {"rain": rain, "": beauty, "depth.Z": depth})
    raw, names, ptype = read_raw(tmp_path / "aov.exr")
    assert ptype == "half"
    assert set(names) == {"R", "G", "B", "rain.R", "rain.G", "rain.B", "rain.A", "depth.Z"}
    got = {n: raw[..., i] for i, n in enumerate(names)}
    for i, c in enumerate("RGBA"):
        np.testing.assert_allclose(got[f"rain.{c}"], rain[..., i], rtol=1e-3)
    for i, c in enumerate("RGB"):
        np.testing.assert_allclose(got[c], beauty[..., i], rtol=1e-3)
    np.testing.assert_allclose(got["depth.Z"], depth, rtol=1e-3)
    write_exr_layers(tmp_path / "f.exr", {"beauty": beauty, "splash": rain}, dtype="float")
    raw, names, ptype = read_raw(tmp_path / "f.exr")
    assert ptype == "float" and "splash.A" in names and "R" in names
    np.testing.assert_array_equal(read_image(tmp_path / "f.exr", channels=["splash.G"])[..., 0], rain[..., 1])


def test_exr_layers_errors(tmp_path):
    with pytest.raises(SettingsError, match="use a .exr path"):
        write_exr_layers(tmp_path / "a.png", {"rain": np.zeros((2, 2, 4))})
    with pytest.raises(ValueError, match="layer 'b'"):
        write_exr_layers(tmp_path / "a.exr", {"a": np.zeros((2, 2, 3)), "b": np.zeros((3, 2, 3))})
    assert os.listdir(tmp_path) == []


# ---- masks ----------------------------------------------------------------------------


def test_label_masks_8_and_16_bit(tmp_path):
    for dtype, top in [(np.uint8, 255), (np.uint16, 65535)]:
        labels = np.array([[0, 1, 2], [top, 7, 0]], dtype)
        write_raw(tmp_path / "m.png", labels)
        out = read_mask_labels(tmp_path / "m.png")
        assert out.dtype == np.int32
        np.testing.assert_array_equal(out, labels.astype(np.int32))


def test_label_mask_with_alpha_is_not_premultiplied(tmp_path):
    ya = np.zeros((2, 2, 2), np.uint8)
    ya[..., 0], ya[..., 1] = 9, 0  # label 9, fully transparent
    write_raw(tmp_path / "m.png", ya, channels=["Y", "A"])
    np.testing.assert_array_equal(read_mask_labels(tmp_path / "m.png"), 9)


def test_label_mask_refuses_colour_and_jpeg(tmp_path):
    grey_rgb = np.repeat(np.array([[[1], [2]]], np.uint8), 3, axis=2)
    write_raw(tmp_path / "g.png", grey_rgb)
    np.testing.assert_array_equal(read_mask_labels(tmp_path / "g.png"), [[1, 2]])
    colour = grey_rgb.copy()
    colour[0, 0] = (255, 0, 0)
    write_raw(tmp_path / "c.png", colour)
    with pytest.raises(InputError, match=r"colour image.*\[colors\]") as e:
        read_mask_labels(tmp_path / "c.png")
    assert_one_line_naming(e, tmp_path / "c.png")
    write_raw(tmp_path / "m.jpg", np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match="lossy JPEG"):
        read_mask_labels(tmp_path / "m.jpg")
    write_raw(tmp_path / "f.exr", np.full((2, 2), 1.5, np.float32), channels=["Y"])
    with pytest.raises(InputError, match="non-integer"):
        read_mask_labels(tmp_path / "f.exr")


def test_colour_masks(tmp_path):
    rgb = np.array([[[255, 0, 0], [0, 128, 255]]], np.uint8)
    write_raw(tmp_path / "p.png", rgb)
    np.testing.assert_array_equal(read_mask_rgb(tmp_path / "p.png"), rgb)
    write_raw(tmp_path / "p16.png", rgb.astype(np.uint16) * 257)
    np.testing.assert_array_equal(read_mask_rgb(tmp_path / "p16.png"), rgb)
    rgba = np.concatenate([rgb, np.zeros((1, 2, 1), np.uint8)], axis=2)
    write_raw(tmp_path / "pa.png", rgba, channels=["R", "G", "B", "A"])
    np.testing.assert_array_equal(read_mask_rgb(tmp_path / "pa.png"), rgb)
    write_raw(tmp_path / "f.exr", np.zeros((2, 2, 3), np.float32))
    with pytest.raises(InputError, match="8-bit"):
        read_mask_rgb(tmp_path / "f.exr")


def test_missing_and_corrupt_masks(tmp_path):
    with pytest.raises(InputError, match="mask not found") as e:
        read_mask_labels(tmp_path / "none.png")
    assert_one_line_naming(e, tmp_path / "none.png")
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"x" * 50)
    with pytest.raises(InputError, match="cannot read mask") as e:
        read_mask_rgb(tmp_path / "bad.png")
    assert_one_line_naming(e, tmp_path / "bad.png")


@pytest.mark.parametrize("transfer", ["srgb", "rec709", "linear"])
def test_fast_8_bit_encoding_is_the_exact_rounding_up_to_boundary_ties(transfer):
    from compositor.io._transfer import encode

    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(0.0, 1.0, 200_000), rng.uniform(0.0, 0.01, 50_000)])
    x = x.astype(np.float32)
    fast = encode_integers(x, transfer, np.uint8).astype(np.int64)
    exact_real = np.clip(encode(x.astype(np.float64), transfer), 0, 1) * 255
    # never more than half a code (plus half a bin) from the exact encoded value
    assert np.abs(fast - exact_real).max() <= 0.5 + 255 * 2.0**-12
    exact = np.floor(exact_real + 0.5).astype(np.int64)
    off = fast != exact
    assert off.mean() < 0.02
    # where they differ, the exact value is within half a table bin (2^-12 relative,
    # <= 255 * 2^-12 codes since d code / d ln x <= 255) of a rounding boundary
    frac = exact_real[off] - np.floor(exact_real[off])
    assert np.all(np.abs(frac - 0.5) <= 255 * 2.0**-12)
