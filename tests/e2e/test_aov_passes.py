"""AOV passes that drop into a compositor (issue 18): layout, header, and the beauty rebuilt from
the written passes with the Nuke graph of docs/nuke.md (Merge over: rain over splash over plate)."""

from __future__ import annotations

import numpy as np
import OpenImageIO as oiio
import pytest
from e2e_helpers import rainify, street_args

from compositor.io import open_source, read_depth
from compositor.io._aov import read_aov_exr

FRAMES = "2-3"


@pytest.fixture(scope="module", params=["single", "multi"])
def passes(request, small_street, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"aov_{request.param}")
    rainify(
        *street_args(small_street),
        "-o", out / "beauty.####.exr",
        "--aov", out / "aov.####.exr",
        "--aov-parts", request.param,
        "--aov-precision", "float",
        "--frames", FRAMES,
        "--rain-rate", "25",
        "--seed", "5",
        "--no-progress",
    )  # fmt: skip
    return {"dir": out, "parts": request.param, "scene": small_street}


def test_layout_is_what_nuke_reads(passes):
    ch = read_aov_exr(passes["dir"] / "aov.0002.exr")
    expected = {"R", "G", "B", "A", "depth.Z"} | {
        f"{layer}.{c}" for layer in ("rain", "splash") for c in "RGBA"
    }
    assert set(ch) == expected
    np.testing.assert_array_equal(ch["A"], 1.0)  # the base RGBA is the opaque beauty
    for layer in ("rain", "splash"):
        a = ch[f"{layer}.A"]
        assert a.max() > 0.01 and a.min() >= 0.0 and a.max() <= 1.0  # coverage, normalised
    inp = oiio.ImageInput.open(str(passes["dir"] / "aov.0002.exr"))
    try:
        subimages = 0
        while inp.seek_subimage(subimages, 0):
            spec = inp.spec()
            assert spec.getattribute("oiio:ColorSpace") == "lin_rec709_scene"
            assert tuple(spec.getattribute("FramesPerSecond")) == (24, 1)
            assert spec.getattribute("PixelAspectRatio") == 1.0
            assert (spec.x, spec.y, spec.width, spec.height) == (0, 0, 160, 90)  # data window
            assert (spec.full_width, spec.full_height) == (160, 90)  # = display window
            subimages += 1
    finally:
        inp.close()
    assert subimages == (1 if passes["parts"] == "single" else 4)


def test_depth_z_is_the_filled_depth_the_render_used(passes):
    ch = read_aov_exr(passes["dir"] / "aov.0002.exr")
    # the street's only holes are its sky (+inf, the map's 'sky' label), which the render keeps
    # as no surface; read with --holes sky, the depth has them as NaN
    depth = read_depth(str(passes["scene"]["depth"]), holes="sky").for_index(0)
    hole = ~(np.isfinite(depth) & (depth > 0))
    assert hole.any() and not hole.all()
    np.testing.assert_array_equal(ch["depth.Z"][~hole], depth[~hole])  # float32 stored as float32
    assert np.all(ch["depth.Z"][hole] >= 1e38)  # "no surface"


def test_beauty_is_rebuilt_from_the_passes_with_merge_over(passes):
    source = open_source(str(passes["scene"]["input"]))
    plates = dict(source.iter_frames([1, 2]))  # frame numbers 2 and 3 (the input starts at 1)
    for k, index in ((2, 1), (3, 2)):
        ch = read_aov_exr(passes["dir"] / f"aov.{k:04d}.exr")
        plate = plates[index]
        rain = np.stack([ch[f"rain.{c}"] for c in "RGBA"], axis=-1)
        splash = np.stack([ch[f"splash.{c}"] for c in "RGBA"], axis=-1)
        # Nuke: Merge(over) A=splash B=plate, then Merge(over) A=rain B=that: A + B (1 - a);
        # the render's order, front first: rain, splash, plate
        under = splash[..., :3] + (1.0 - splash[..., 3:]) * plate
        rebuilt = rain[..., :3] + (1.0 - rain[..., 3:]) * under
        beauty = np.stack([ch[c] for c in "RGB"], axis=-1)
        assert np.abs(beauty - plate).max() > 0.05  # there is rain to rebuild
        np.testing.assert_allclose(rebuilt, beauty, atol=1e-4, rtol=0)  # float32 GL vs numpy
        out = oiio.ImageBuf(str(passes["dir"] / f"beauty.{k:04d}.exr")).get_pixels(oiio.FLOAT)[..., :3]
        # the same beauty as the -o frames, which are stored as half (11-bit mantissa: 2^-11 relative)
        np.testing.assert_allclose(out, beauty, rtol=2.0**-11, atol=1e-7)
