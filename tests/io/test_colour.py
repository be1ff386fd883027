"""Colour management through OpenColorIO (issue 18): the fast path equals OCIO's processor,
colour spaces resolve by name and alias, bad names and configs are refused, and an ACEScg
plate goes through the CLI to linear Rec.709 and back."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from compositor.errors import InputError, SettingsError
from compositor.io._colour import (
    ALIASES,
    ColourProcessor,
    active_config,
    fast_transfer,
    resolve_colorspace,
    working_space,
)
from compositor.io._transfer import decode_integers, encode_integers

REPO = Path(__file__).resolve().parents[2]

#: ACEScg (AP1) -> linear Rec.709, from the AP1 and Rec.709 primaries with the CAT02 D60->D65
#: adaptation, as published to 5 decimals (e.g. colour-science, the ACES CTL utilities): an
#: independent reference for the OCIO path.
AP1_TO_REC709 = np.array(
    [
        [1.70505, -0.62179, -0.08326],
        [-0.13026, 1.14080, -0.01055],
        [-0.02400, -0.12897, 1.15297],
    ]
)


@pytest.fixture(autouse=True)
def _default_config(monkeypatch):
    monkeypatch.delenv("OCIO", raising=False)


@pytest.mark.parametrize(
    ("transfer", "dtype"),
    [("srgb", np.uint8), ("srgb", np.uint16), ("rec709", np.uint8)],
)
def test_fast_path_is_ocios_own_transform_within_one_code(transfer, dtype):
    top = np.iinfo(dtype).max
    codes = np.arange(top + 1, dtype=dtype)
    rgb_codes = np.repeat(codes[:, None], 3, axis=1)
    ocio_decode = ColourProcessor(resolve_colorspace(transfer, "t"), working_space())
    ocio_encode = ColourProcessor(working_space(), resolve_colorspace(transfer, "t"))
    # decode: our linear values, encoded back by OCIO, land on the same code (+-1)
    ours = decode_integers(rgb_codes, transfer)
    theirs = ocio_decode(rgb_codes.astype(np.float32) / top)
    back = np.rint(np.clip(ocio_encode(ours), 0, 1) * top)
    assert np.abs(back - rgb_codes).max() <= 1
    # and the two linear values are the same code apart: compare through our encoder
    assert np.abs(encode_integers(theirs, transfer, dtype).astype(np.int64) - rgb_codes).max() <= 1
    # encode: a linear ramp through both encoders
    ramp = np.repeat(np.linspace(-0.05, 1.1, 20001, dtype=np.float32)[:, None], 3, axis=1)
    mine = encode_integers(ramp, transfer, dtype).astype(np.int64)
    ocio = np.rint(np.clip(ocio_encode(ramp), 0, 1) * top).astype(np.int64)
    assert np.abs(mine - ocio).max() <= 1


def test_rec709_fast_path_differs_from_camera_rec709_only_by_the_rounded_constants():
    # 16-bit: rainify's exact-constant BT.709 curve vs the config's 1.099 / 0.018 (module doc)
    codes = np.repeat(np.arange(65536, dtype=np.uint16)[:, None], 3, axis=1)
    ocio_encode = ColourProcessor(working_space(), "Camera Rec.709")
    back = np.rint(np.clip(ocio_encode(decode_integers(codes, "rec709")), 0, 1) * 65535)
    assert np.abs(back - codes).max() <= 16
    assert fast_transfer("rec709", "f") == "rec709" and fast_transfer("Camera Rec.709", "f") is None


def test_the_one_code_check_catches_a_wrong_curve():
    # the companion: gamma 2.2 instead of the piecewise sRGB curve is many codes away
    ours = decode_integers(np.repeat(np.arange(256, dtype=np.uint8)[:, None], 3, axis=1), "srgb")
    g22 = ColourProcessor(working_space(), resolve_colorspace("Gamma 2.2 Encoded Rec.709", "t"))
    assert np.abs(np.rint(np.clip(g22(ours), 0, 1) * 255) - np.arange(256)[:, None]).max() > 1


def test_names_aliases_and_the_working_space():
    assert working_space() == "Linear Rec.709 (sRGB)"
    assert resolve_colorspace("linear", "f") == working_space()
    for alias, name in ALIASES.items():
        if alias != "linear":
            assert resolve_colorspace(alias, "f") == name
    assert resolve_colorspace("lin_ap1", "f") == "ACEScg"  # a config alias
    assert fast_transfer("sRGB Encoded Rec.709 (sRGB)", "f") == "srgb"
    assert fast_transfer("lin_srgb", "f") == "linear"
    assert fast_transfer("ACEScg", "f") is None
    assert "ARRI LogC4" in active_config().getColorSpaceNames()


def test_unknown_colour_space_names_the_flag_and_the_closest():
    with pytest.raises(
        SettingsError, match=r"--colorspace: unknown colour space 'ACEScgg'.*closest: 'ACEScg'"
    ):
        resolve_colorspace("ACEScgg", "--colorspace")


def test_ocio_path_matches_the_published_ap1_matrix():
    rng = np.random.default_rng(1)
    ap1 = rng.uniform(0.0, 2.0, (1000, 3)).astype(np.float32)
    got = ColourProcessor("ACEScg", working_space())(ap1)
    np.testing.assert_allclose(got, ap1 @ AP1_TO_REC709.T, atol=2e-4 * 4)  # 5-decimal matrix x values <= 2


def _run(*args, env=None):
    import os

    return subprocess.run(
        [sys.executable, "-m", "compositor", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
        env={**os.environ, **(env or {})},
    )


def _write(path, array, channels):
    a = np.ascontiguousarray(array, np.float32)
    spec = oiio.ImageSpec(a.shape[1], a.shape[0], a.shape[2], oiio.FLOAT)
    spec.channelnames = tuple(channels)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(a)
    out.close()


@pytest.fixture(scope="module")
def acescg_plate(tmp_path_factory):
    d = tmp_path_factory.mktemp("acescg")
    rng = np.random.default_rng(2)
    plate = rng.uniform(0.02, 0.9, (24, 32, 3)).astype(np.float32)
    for k in (1, 2):
        _write(d / f"plate.{k:04d}.exr", plate, ["R", "G", "B"])
    _write(d / "depth.exr", np.full((24, 32, 1), 5.0, np.float32), ["Z"])
    return d, plate


def test_an_acescg_plate_through_the_cli(acescg_plate, tmp_path):
    d, plate = acescg_plate
    common = [d / "plate.####.exr", "--depth", d / "depth.exr", "--rain-rate", "0", "--no-progress"]
    proc = _run(
        *common, "--colorspace", "ACEScg", "--output-colorspace", "linear", "-o", tmp_path / "lin.####.exr"
    )
    assert proc.returncode == 0, proc.stderr
    out = oiio.ImageBuf(str(tmp_path / "lin.0001.exr")).get_pixels(oiio.FLOAT)[..., :3]
    # no rain: the frame is the plate in the working space (EXR output is half: 2^-11 relative)
    np.testing.assert_allclose(out, plate @ AP1_TO_REC709.T, rtol=2.0**-10, atol=1e-3)
    # without --output-colorspace the output is in the plate's space: a round trip
    proc = _run(*common, "--colorspace", "lin_ap1", "-o", tmp_path / "cg.####.exr")
    assert proc.returncode == 0, proc.stderr
    back = oiio.ImageBuf(str(tmp_path / "cg.0001.exr")).get_pixels(oiio.FLOAT)[..., :3]
    np.testing.assert_allclose(back, plate, rtol=2.0**-10, atol=1e-5)


def test_bad_colour_space_and_config_on_the_cli(acescg_plate, tmp_path):
    d, _ = acescg_plate
    common = [d / "plate.####.exr", "--depth", d / "depth.exr", "--rain-rate", "0", "--no-progress"]
    proc = _run(*common, "--colorspace", "LogC", "-o", tmp_path / "o.####.exr")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "--colorspace: unknown colour space 'LogC'" in proc.stderr and "closest" in proc.stderr
    proc = _run(*common, "--output-colorspace", "nope", "-o", tmp_path / "o.####.exr")
    assert proc.returncode == 2 and "--output-colorspace: unknown colour space 'nope'" in proc.stderr
    proc = _run(
        *common,
        "--colorspace",
        "ACEScg",
        "-o",
        tmp_path / "o.####.exr",
        env={"OCIO": str(tmp_path / "x.ocio")},
    )
    assert proc.returncode == 2 and "$OCIO" in proc.stderr and proc.stderr.count("\n") == 1
    proc = _run(*common, "--colorspace", "ACEScg", "--transfer", "srgb", "-o", tmp_path / "o.####.exr")
    assert proc.returncode == 2 and "either --transfer or --colorspace" in proc.stderr
    assert not list(tmp_path.iterdir())


def test_a_bad_ocio_config_is_an_input_error(monkeypatch, tmp_path):
    from compositor.io import _colour

    monkeypatch.setenv("OCIO", str(tmp_path / "missing.ocio"))
    with pytest.raises(InputError, match=r"\$OCIO"):
        _colour.active_config()


def test_an_envmap_tagged_acescg_is_converted_to_the_working_space(tmp_path):
    from compositor.io import read_envmap

    colour = np.array([0.5, 0.4, 0.3], np.float32)  # positive in both spaces (maps clip < 0)
    for tag in ("ACEScg", None):
        a = np.broadcast_to(colour, (8, 16, 3))
        spec = oiio.ImageSpec(16, 8, 3, oiio.FLOAT)
        if tag:
            spec.attribute("oiio:ColorSpace", tag)
        path = str(tmp_path / f"env_{tag}.exr")
        out = oiio.ImageOutput.create(path)
        out.open(path, spec)
        out.write_image(np.ascontiguousarray(a))
        out.close()
        env = read_envmap(path, (0.0, -1.0, 0.0))
        want = colour @ AP1_TO_REC709.T if tag else colour
        np.testing.assert_allclose(env.latlong[3, 5], want, atol=1e-3)  # 5-decimal matrix


def test_a_preview_still_is_written_in_the_output_colour_space(acescg_plate, tmp_path):
    d, plate = acescg_plate
    proc = _run(d / "plate.####.exr", "--depth", d / "depth.exr", "--rain-rate", "0", "--no-progress",
                "--colorspace", "ACEScg", "--output-colorspace", "lin_rec709", "--preview", "1",
                "-o", tmp_path / "still.exr")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = oiio.ImageBuf(str(tmp_path / "still.exr")).get_pixels(oiio.FLOAT)[..., :3]
    np.testing.assert_allclose(out, plate @ AP1_TO_REC709.T, rtol=2.0**-10, atol=1e-3)  # 5-decimal matrix


@pytest.mark.parametrize(
    ("space", "trc", "primaries"),
    [
        ("Camera Rec.709", 1, 1),  # the BT.709 curve and primaries
        ("sRGB - Display", 13, 1),  # IEC 61966-2-1
        ("ACEScct", 2, 2),  # a log curve and AP1 primaries FFmpeg has no tag for: unspecified
        ("Linear P3-D65", 8, 12),  # linear, P3-D65 primaries (SMPTE EG 432)
    ],
)
def test_a_video_in_an_ocio_colour_space_is_tagged_with_its_curve(
    acescg_plate, tmp_path, space, trc, primaries
):
    # the codes are in the output colour space; the stream's tags must say so (they used to
    # say "linear" and BT.709 for every OCIO space, which a player then shows wrongly)
    import av

    d, _ = acescg_plate
    out = tmp_path / "o.mov"
    proc = _run(
        d / "plate.####.exr", "--depth", d / "depth.exr", "--rain-rate", "0", "--no-progress",
        "--colorspace", "ACEScg", "--output-colorspace", space, "-o", out, "--codec", "prores_ks",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with av.open(str(out)) as c:
        cc = c.streams.video[0].codec_context
        assert (int(cc.color_trc), int(cc.color_primaries)) == (trc, primaries)
