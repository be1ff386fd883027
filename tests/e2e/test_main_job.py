"""The main job through the CLI, as a user runs it (issue 2, "Done when")."""

from __future__ import annotations

import av
import numpy as np
import pytest
from e2e_helpers import rainify, read_exr_channels, street_args, write_exr, write_png


def _video_facts(path):
    with av.open(str(path)) as c:
        v = c.streams.video[0]
        n = sum(1 for _ in c.decode(video=0))
        has_audio = len(c.streams.audio) > 0
        return n, v.average_rate, v.codec_context.width, v.codec_context.height, has_audio


def test_sample_keeps_frame_count_fps_size_and_audio(small_street, tmp_path):
    s = small_street
    out = tmp_path / "rain.mp4"
    rainify(
        *street_args(s),
        "--rain-rate",
        "25",
        "-o",
        out,
        "--no-progress",
    )
    n_in, fps_in, w_in, h_in, audio_in = _video_facts(s["input"])
    n_out, fps_out, w_out, h_out, audio_out = _video_facts(out)
    assert (n_out, fps_out, w_out, h_out) == (n_in, fps_in, w_in, h_in)
    assert audio_in and audio_out


def test_rain_changes_the_frames_and_is_deterministic(small_street, tmp_path):
    s = small_street
    common = [
        *street_args(s),
        "--rain-rate",
        "50",
        "--no-progress",
        "--frames",
        "2-3",
    ]
    rainify(*common, "-o", tmp_path / "a.####.exr", "--seed", "4")
    rainify(*common, "-o", tmp_path / "b.####.exr", "--seed", "4")
    rainify(*common, "-o", tmp_path / "c.####.exr", "--seed", "5")
    a = read_exr_channels(tmp_path / "a.0002.exr")
    b = read_exr_channels(tmp_path / "b.0002.exr")
    c = read_exr_channels(tmp_path / "c.0002.exr")
    np.testing.assert_array_equal(a["R"], b["R"])
    assert np.abs(a["R"] - c["R"]).max() > 0.01


def test_far_half_gets_more_rain_coverage_than_near_half(tmp_path):
    """A wall at 1 m on the left, 30 m on the right: rain.A covers the far half several times more."""
    w, h, n = 96, 54, 3
    frames = np.full((h, w, 3), 0.2, np.float32)
    for k in range(1, n + 1):
        write_exr(tmp_path / f"plate.{k:04d}.exr", frames, ["R", "G", "B"])
    depth = np.full((h, w), 30.0, np.float32)
    depth[:, : w // 2] = 1.0
    write_exr(tmp_path / "depth.exr", depth, ["Z"])
    env = np.full((16, 32, 3), 1.0, np.float32)
    write_exr(tmp_path / "env.exr", env, ["R", "G", "B"])
    rainify(
        tmp_path / "plate.####.exr",
        "--depth",
        tmp_path / "depth.exr",
        "--env",
        tmp_path / "env.exr",
        "--rain-rate",
        "25",
        "--no-splashes",
        "-o",
        tmp_path / "out.####.exr",
        "--aov",
        tmp_path / "aov.####.exr",
        "--no-progress",
    )
    near, far = [], []
    for k in range(1, n + 1):
        ch = read_exr_channels(tmp_path / f"aov.{k:04d}.exr")
        assert {"rain.R", "rain.G", "rain.B", "rain.A", "R", "G", "B"} <= set(ch)
        near.append(ch["rain.A"][:, : w // 2].mean())
        far.append(ch["rain.A"][:, w // 2 :].mean())
    assert np.mean(far) > 3.0 * np.mean(near) > 0


def _read_png(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        return inp.read_image(oiio.UINT8)
    finally:
        inp.close()


def test_a_photo_with_holes_in_its_depth_renders(tmp_path):
    """NaN, inf, zero and negative depth are 'no surface', never a crash, and never poison the
    picture: without rain the photo comes back unchanged, with rain the surfaces keep their
    picture under sparse streaks."""
    w, h = 80, 60
    rng = np.random.default_rng(0)
    photo = (rng.random((h, w, 3)) * 255).astype(np.uint8)
    write_png(tmp_path / "photo.png", photo)
    depth = np.full((h, w), 4.0, np.float32)
    depth[:10] = np.inf
    depth[20:30, 10:20] = np.nan
    depth[40:45] = 0.0
    depth[50:] = -3.0
    write_exr(tmp_path / "depth.exr", depth, ["Z"])
    mask = np.ones((h, w), np.uint8)
    write_png(tmp_path / "mask.png", mask)
    common = [tmp_path / "photo.png", "--depth", tmp_path / "depth.exr", "--mask", tmp_path / "mask.png"]
    rainify(*common, "--rain-rate", "0", "-o", tmp_path / "dry.png", "--no-progress")
    proc = rainify(*common, "-o", tmp_path / "out.png", "--no-progress")
    dry, out = _read_png(tmp_path / "dry.png"), _read_png(tmp_path / "out.png")
    assert dry.shape == out.shape == (h, w, 3) and out.dtype == np.uint8, proc.stderr
    # no rain: every pixel, holes included, is the photo's (8-bit decode/encode is exact)
    np.testing.assert_array_equal(dry, photo)
    surface = np.isfinite(depth) & (depth > 0)
    changed = np.abs(out.astype(int) - photo).max(axis=-1) > 0
    # rain over the 4 m wall (43 % of its pixels touched at 10 mm/h) and in front of the holes
    assert changed[surface].mean() > 0.1 and changed[~surface].mean() > 0.1
    # ... as sparse streaks, not a veil: the wall's picture survives (measured: correlation
    # 1.000, mean change 0.3 codes)
    a, b = out[surface].astype(float).ravel(), photo[surface].astype(float).ravel()
    assert np.corrcoef(a, b)[0, 1] > 0.99
    assert np.abs(a - b).mean() < 3.0


@pytest.mark.parametrize("spec", ["2-3", "1-5x2"])
def test_frames_option_renders_exactly_those_frames(small_street, tmp_path, spec):
    from compositor.farm.framespec import parse_frame_spec

    s = small_street
    rainify(
        *street_args(s),
        "--frames",
        spec,
        "-o",
        tmp_path / "f.%04d.png",
        "--no-progress",
    )
    written = sorted(int(p.name.split(".")[1]) for p in tmp_path.glob("f.*.png"))
    assert written == parse_frame_spec(spec)


def test_preview_writes_one_still(small_street, tmp_path):
    """The still is frame 3 exactly as a render of the shot gives it: the plate's size, RGB,
    with rain over the plate's picture."""
    s = small_street
    rainify(*street_args(s), "--preview", "3", "-o", tmp_path / "still.png", "--no-progress")
    rainify(*street_args(s), "--frames", "3", "-o", tmp_path / "f.####.png", "--no-progress")
    still = _read_png(tmp_path / "still.png")
    n_in, _, w_in, h_in, _ = _video_facts(s["input"])
    assert still.shape == (h_in, w_in, 3) and still.dtype == np.uint8
    frame3 = _read_png(tmp_path / "f.0003.png")
    # the still goes through the float composite, the sequence through the code-value one
    # (README, "Passes on the GL side"): they agree to one code where a value rounds apart
    # (measured: 0.4 % of the values)
    off = np.abs(still.astype(int) - frame3)
    assert off.max() <= 1 and (off > 0).mean() < 0.02, ((off > 0).mean(), off.max())
    with av.open(str(s["input"])) as c:
        plate = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)][2]  # frame 3 of 1..n
    diff = np.abs(still.astype(int) - plate).max(axis=-1)
    # rain: pixels change by more than the few codes two decoders of the plate can differ by
    # (measured at 10 mm/h: 13.7 % of the pixels by more than 8 codes) ...
    assert (diff > 8).mean() > 0.02, (diff > 8).mean()
    # ... over the plate's frame 3, not a veil (measured: correlation 0.997)
    corr = np.corrcoef(still.astype(float).ravel(), plate.astype(float).ravel())[0, 1]
    assert corr > 0.98, corr
