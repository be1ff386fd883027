"""The moving-camera sample (samples/dolly) renders through the README's command."""

from __future__ import annotations

import importlib.util

import av
import numpy as np
from e2e_helpers import REPO, rainify


def _frames(path):
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24").astype(np.float64) for f in c.decode(video=0)]


def test_the_dolly_sample_renders_with_its_track(tmp_path):
    spec = importlib.util.spec_from_file_location("make_dolly", REPO / "samples" / "dolly" / "make_dolly.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(["--width", "160", "--height", "90", "--frames", "4", "--out", str(tmp_path)])
    out = tmp_path / "rain.mp4"
    rainify(
        tmp_path / "dolly.mp4",
        "--depth", tmp_path / "depth.####.exr",
        "--camera", tmp_path / "dolly.chan",
        "--env", tmp_path / "env.exr",
        "--mask", tmp_path / "mask.####.png",  # per frame: label 0 is the sky (the depth's +inf)
        "--materials", tmp_path / "materials.toml",
        # the streaks and fog alone here; the README command's splashes are checked below
        "--no-splashes",
        "--rain", "heavy",
        "-o", out,
        "--no-progress",
    )  # fmt: skip
    plate, rain = _frames(tmp_path / "dolly.mp4"), _frames(out)
    assert len(rain) == len(plate) == 4
    for a, b in zip(plate, rain, strict=True):
        diff = b - a
        # rain adds light here and there (streaks, fog over the far street), it does not
        # repaint the frame: most pixels within a few codes of the plate, some brighter
        assert np.mean(np.abs(diff) > 6) > 0.005
        assert np.median(np.abs(diff)) < 4
    # the camera moves: the plates differ from frame to frame by more than the rain does
    assert np.abs(plate[3] - plate[0]).mean() > 2.0
    # the mask sequence follows the camera: each frame's sky label is exactly where that
    # frame's depth has no surface, and the labels move from frame to frame as the plate does
    import OpenImageIO as oiio

    def pixels(name, fmt):
        return oiio.ImageBuf(str(tmp_path / name)).get_pixels(fmt)[..., 0]

    masks = [pixels(f"mask.{k:04d}.png", oiio.UINT8) for k in range(1, 5)]
    for k, labels in enumerate(masks, start=1):
        np.testing.assert_array_equal(labels == 0, ~np.isfinite(pixels(f"depth.{k:04d}.exr", oiio.FLOAT)))
        assert {1, 2, 3} <= set(np.unique(labels).tolist())  # asphalt road, concrete pavement, brick walls
    assert np.mean(masks[3] != masks[0]) > 0.01

    # The README's command also draws the splashes (world-locked for the moving camera): they
    # land on the ground of every frame's own mask, never in that frame's sky.
    from compositor.io._aov import read_aov_exr

    rainify(
        tmp_path / "dolly.mp4",
        "--depth", tmp_path / "depth.####.exr",
        "--camera", tmp_path / "dolly.chan",
        "--env", tmp_path / "env.exr",
        "--mask", tmp_path / "mask.####.png",
        "--materials", tmp_path / "materials.toml",
        "--rain", "heavy",
        "--frames", "3-4",
        "--aov", tmp_path / "aov.####.exr", "--aov-precision", "float",
        "-o", tmp_path / "splashes.mp4",
        "--no-progress",
    )  # fmt: skip
    for k in (3, 4):
        splash_alpha = read_aov_exr(tmp_path / f"aov.{k:04d}.exr")["splash.A"]
        ground = masks[k - 1] == 1  # the asphalt road
        assert np.mean(splash_alpha[ground] > 1e-3) > 0.02
        assert splash_alpha[masks[k - 1] == 0].max() < 1e-6
