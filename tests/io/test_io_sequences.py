"""Image sequences in and out: paddings, formats, transfer, gaps, atomic frames."""

from __future__ import annotations

import os
from fractions import Fraction

import numpy as np
import pytest
from io_helpers import assert_one_line_naming, read_raw, write_raw

from compositor.errors import InputError, SettingsError
from compositor.io import (
    ImageSequenceSink,
    ImageSequenceSource,
    linear_to_srgb,
    open_sink,
    open_source,
    parse_pattern,
    srgb_to_linear,
)


def _frames(n=3, h=6, w=5, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.uniform(0.0, 1.0, (h, w, 3)).astype(np.float32) for _ in range(n)]


@pytest.mark.parametrize(
    "pattern, names",
    [
        ("shot.####.exr", ["shot.0001.exr", "shot.0002.exr", "shot.0003.exr"]),
        ("shot.%04d.exr", ["shot.0001.exr", "shot.0002.exr", "shot.0003.exr"]),
        ("shot_%d.exr", ["shot_1.exr", "shot_2.exr", "shot_3.exr"]),
        ("shot.@.exr", ["shot.1.exr", "shot.2.exr", "shot.3.exr"]),
        ("shot.##.exr", ["shot.01.exr", "shot.02.exr", "shot.03.exr"]),
    ],
)
def test_exr_sequence_roundtrip_with_each_padding(tmp_path, pattern, names):
    frames = _frames()
    with open_sink(tmp_path / pattern, width=5, height=6, fps=24) as sink:
        assert isinstance(sink, ImageSequenceSink)
        for n, f in enumerate(frames, start=1):
            sink.write(f, n)
    assert sorted(os.listdir(tmp_path)) == names
    with open_source(tmp_path / pattern) as src:
        assert isinstance(src, ImageSequenceSource)
        assert src.frame_numbers == [1, 2, 3] and src.n_frames == 3
        assert (src.width, src.height, src.transfer) == (5, 6, "linear")
        for i, f in src.iter_frames():
            np.testing.assert_allclose(f, frames[i], rtol=1e-3)  # half float


def test_exr_default_is_half_and_float_on_request(tmp_path):
    frame = np.full((4, 4, 3), 1.0 / 3.0, np.float32)
    with open_sink(tmp_path / "h.####.exr", width=4, height=4, fps=24) as sink:
        sink.write(frame, 7)
    with open_sink(tmp_path / "f.####.exr", width=4, height=4, fps=24, image_dtype="float") as s:
        s.write(frame, 7)
    half, names, ptype = read_raw(tmp_path / "h.0007.exr")
    assert ptype == "half" and names == ("R", "G", "B")
    full, _, ptype = read_raw(tmp_path / "f.0007.exr")
    assert ptype == "float"
    np.testing.assert_array_equal(full, frame)


def test_png_sequence_is_srgb_encoded_8_and_16_bit(tmp_path):
    frame = np.full((4, 6, 3), 0.18, np.float32)
    for dtype, top in [("uint8", 255), ("uint16", 65535)]:
        with open_sink(tmp_path / f"{dtype}.%03d.png", width=6, height=4, fps=24, image_dtype=dtype) as sink:
            sink.write(frame, 5)
        raw, _, ptype = read_raw(tmp_path / f"{dtype}.005.png")
        assert ptype == dtype
        expected = np.round(float(linear_to_srgb(np.float32(0.18))) * top)
        assert np.all(raw == expected)
        with open_source(tmp_path / f"{dtype}.%03d.png") as src:
            assert src.transfer == "srgb" and src.frame_numbers == [5]
            np.testing.assert_allclose(src.read(0), srgb_to_linear(expected / top), rtol=1e-6)
            np.testing.assert_allclose(src.read(0), 0.18, rtol=1e-2 if top == 255 else 1e-4)


def test_png_codes_roundtrip_exactly(tmp_path):
    # every 8-bit code decoded to linear and encoded again gives the same code
    codes = np.arange(256, dtype=np.uint8).reshape(16, 16)
    img = np.repeat(codes[:, :, None], 3, axis=2)
    write_raw(tmp_path / "in.0001.png", img)
    with open_source(tmp_path / "in.####.png") as src:
        linear = src.read(0)
    with open_sink(tmp_path / "out.####.png", width=16, height=16, fps=24) as sink:
        sink.write(linear, 1)
    out, _, _ = read_raw(tmp_path / "out.0001.png")
    np.testing.assert_array_equal(out, img)


def test_jpeg_sequence(tmp_path):
    frame = np.full((8, 8, 3), 0.5, np.float32)
    with open_sink(tmp_path / "j.@.jpg", width=8, height=8, fps=24) as sink:
        sink.write(frame, 12)
    with open_source(tmp_path / "j.@.jpg") as src:
        assert src.frame_numbers == [12]
        np.testing.assert_allclose(src.read(0), 0.5, rtol=0.02)


def test_rgba_png_is_unpremultiplied_and_jpeg_drops_alpha(tmp_path):
    rgba = np.zeros((2, 2, 4), np.float32)
    rgba[..., 3] = 0.5
    rgba[..., :3] = 0.25  # premultiplied: straight colour 0.5
    with open_sink(tmp_path / "a.####.png", width=2, height=2, fps=24) as sink:
        sink.write(rgba, 1)
    raw, names, _ = read_raw(tmp_path / "a.0001.png")
    assert names == ("R", "G", "B", "A")
    assert np.all(raw[..., 3] == 128)
    assert np.all(raw[..., :3] == round(float(linear_to_srgb(np.float32(0.5))) * 255))
    with open_sink(tmp_path / "a.####.exr", width=2, height=2, fps=24) as sink:
        sink.write(rgba, 1)
    raw, names, _ = read_raw(tmp_path / "a.0001.exr")
    assert names == ("R", "G", "B", "A")
    np.testing.assert_allclose(raw, rgba)  # EXR keeps premultiplied values
    with open_sink(tmp_path / "a.####.jpg", width=2, height=2, fps=24) as sink:
        sink.write(rgba, 1)
    raw, names, _ = read_raw(tmp_path / "a.0001.jpg")
    assert names == ("R", "G", "B")


def test_frames_are_written_atomically_and_kept_on_abort(tmp_path):
    sink = open_sink(tmp_path / "out" / "f.####.exr", width=5, height=6, fps=24)
    for n, f in enumerate(_frames(2), start=1):
        sink.write(f, n)
    sink.abort()
    assert sorted(os.listdir(tmp_path / "out")) == ["f.0001.exr", "f.0002.exr"]
    assert sink.written == [str(tmp_path / "out" / f"f.000{i}.exr") for i in (1, 2)]


def test_abort_before_any_frame_removes_the_folder_it_made(tmp_path):
    sink = open_sink(tmp_path / "new" / "deeper" / "f.####.png", width=5, height=6, fps=24)
    sink.abort()
    assert os.listdir(tmp_path) == []


def test_a_failed_frame_write_leaves_no_file(tmp_path, monkeypatch):
    sink = open_sink(tmp_path / "f.####.exr", width=5, height=6, fps=24)

    def disk_full(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", disk_full)
    with pytest.raises(InputError, match="No space left on device") as e:
        sink.write(_frames(1)[0], 1)
    assert_one_line_naming(e, tmp_path / "f.0001.exr")
    assert os.listdir(tmp_path) == []


def test_single_image_output_takes_one_frame(tmp_path):
    with open_sink(tmp_path / "still.png", width=5, height=6, fps=24) as sink:
        sink.write(_frames(1)[0], 1)
        with pytest.raises(SettingsError, match="single image"):
            sink.write(_frames(1)[0], 2)
    assert os.listdir(tmp_path) == ["still.png"]


def test_single_image_input_is_a_one_frame_source(tmp_path):
    write_raw(tmp_path / "photo.png", np.full((3, 4, 3), 255, np.uint8))
    with open_source(tmp_path / "photo.png") as src:
        assert src.n_frames == 1 and src.frame_numbers is None
        np.testing.assert_allclose(src.read(0), 1.0)


def test_grey_and_rgba_inputs_become_rgb(tmp_path):
    write_raw(tmp_path / "g.0001.png", np.full((3, 4), 128, np.uint8))
    write_raw(tmp_path / "g.0002.png", np.full((3, 4), 255, np.uint8))
    with open_source(tmp_path / "g.####.png") as src:
        f = src.read(0)
        assert f.shape == (3, 4, 3)
        np.testing.assert_allclose(f, srgb_to_linear(np.float32(128 / 255)), rtol=1e-6)
    rgba = np.zeros((3, 4, 4), np.uint8)
    rgba[..., 0], rgba[..., 3] = 255, 10
    write_raw(tmp_path / "rgba.png", rgba, channels=["R", "G", "B", "A"])
    with open_source(tmp_path / "rgba.png") as src:
        np.testing.assert_allclose(src.read(0)[..., 0], 1.0)  # not premultiplied by alpha


def test_exr_fps_attribute_and_fps_override(tmp_path):
    write_raw(tmp_path / "s.0001.exr", np.zeros((2, 2, 3), np.float32))
    with open_source(tmp_path / "s.####.exr") as src:
        assert src.fps_fraction == Fraction(24)  # no attribute: the default
    with open_source(tmp_path / "s.####.exr", fps=23.976) as src:
        assert src.fps_fraction == Fraction(24000, 1001)


def test_explicit_transfer_overrides_the_default(tmp_path):
    write_raw(tmp_path / "v.0001.png", np.full((2, 2, 3), 128, np.uint8))
    with open_source(tmp_path / "v.####.png", transfer="linear") as src:
        np.testing.assert_allclose(src.read(0), 128 / 255, rtol=1e-6)
    with pytest.raises(SettingsError, match="unknown transfer"):
        open_source(tmp_path / "v.####.png", transfer="gamma22")


def test_pattern_parsing():
    p = parse_pattern("/a/b/shot.####.exr")
    assert (p.folder, p.prefix, p.suffix, p.padding) == ("/a/b", "shot.", ".exr", 4)
    assert p.format(12) == "/a/b/shot.0012.exr" and p.format(123456) == "/a/b/shot.123456.exr"
    assert p.frame_of_name("shot.0012.exr") == 12
    assert p.frame_of_name("shot.12.exr") is None  # another padding is another sequence
    assert p.frame_of_name("shot.12345.exr") == 12345
    assert parse_pattern("x.%06d.png").padding == 6
    with pytest.raises(SettingsError, match="more than one"):
        parse_pattern("a.##.b.##.exr")


@pytest.mark.parametrize("token", ["#", "####", "@", "@@@", "%d", "%04d", "%4d", "%010d"])
def test_pattern_padding_is_what_fileseq_reads(token):
    import fileseq

    # fileseq parses a pattern whose frame number comes last before the extension
    seq = fileseq.FileSequence(f"shot.{token}.exr", pad_style=fileseq.PAD_STYLE_HASH1)
    p = parse_pattern(f"shot.{token}.exr")
    assert (p.prefix, p.padding, p.suffix) == (seq.basename(), seq.zfill(), seq.extension())
    # and rainify also takes the number before other text (fileseq does not)
    assert parse_pattern(f"shot.{token}_v2.jpg").padding == p.padding


# ---- bad input ------------------------------------------------------------------------


def test_pattern_matching_nothing(tmp_path):
    pattern = tmp_path / "none.####.exr"
    with pytest.raises(InputError, match="no files match") as e:
        open_source(pattern)
    assert_one_line_naming(e, pattern)


def test_pattern_with_another_padding_gets_a_hint(tmp_path):
    write_raw(tmp_path / "s.1.exr", np.zeros((2, 2, 3), np.float32))
    with pytest.raises(InputError, match="padding differs") as e:
        open_source(tmp_path / "s.####.exr")
    assert "s.1.exr" in str(e.value)


def test_pattern_in_a_missing_folder(tmp_path):
    pattern = tmp_path / "nowhere" / "s.####.exr"
    with pytest.raises(InputError, match="does not exist") as e:
        open_source(pattern)
    assert_one_line_naming(e, pattern)


def test_sequence_with_gaps(tmp_path):
    for n in (1, 2, 3, 4, 8, 9, 10):
        write_raw(tmp_path / f"g.{n:04d}.exr", np.zeros((2, 2, 3), np.float32))
    pattern = tmp_path / "g.####.exr"
    with pytest.raises(InputError, match=r"gaps: frames 5-7 are missing \(found 1-4,8-10\)") as e:
        open_source(pattern)
    assert_one_line_naming(e, pattern)


def test_empty_frame_file(tmp_path):
    write_raw(tmp_path / "e.0001.exr", np.zeros((2, 2, 3), np.float32))
    (tmp_path / "e.0002.exr").write_bytes(b"")
    with pytest.raises(InputError, match="empty") as e:
        open_source(tmp_path / "e.####.exr")
    assert_one_line_naming(e, tmp_path / "e.0002.exr")


def test_corrupt_frame_is_named_when_read(tmp_path):
    write_raw(tmp_path / "c.0001.png", np.zeros((2, 2, 3), np.uint8))
    (tmp_path / "c.0002.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    with open_source(tmp_path / "c.####.png") as src:
        src.read(0)
        with pytest.raises(InputError, match="cannot read frame") as e:
            src.read(1)
    assert_one_line_naming(e, tmp_path / "c.0002.png")


def test_frame_of_another_size_is_named(tmp_path):
    write_raw(tmp_path / "m.0001.exr", np.zeros((2, 2, 3), np.float32))
    write_raw(tmp_path / "m.0002.exr", np.zeros((3, 2, 3), np.float32))
    with (
        open_source(tmp_path / "m.####.exr") as src,
        pytest.raises(InputError, match="2x3 but the sequence is 2x2") as e,
    ):
        src.read(1)
    assert_one_line_naming(e, tmp_path / "m.0002.exr")


def test_corrupt_single_image(tmp_path):
    path = tmp_path / "bad.exr"
    path.write_bytes(b"not an exr" * 10)
    with pytest.raises(InputError, match="cannot read image") as e:
        open_source(path)
    assert_one_line_naming(e, path)


def test_sequence_output_over_its_input_is_refused(tmp_path):
    for n in (1, 2):
        write_raw(tmp_path / f"in.{n:04d}.png", np.zeros((2, 2, 3), np.uint8))
    before = (tmp_path / "in.0001.png").read_bytes()
    for out in ["in.####.png", "in.%04d.png", "in.@.png", "in.0001.png"]:
        with pytest.raises(SettingsError, match="is also an input"):
            open_sink(tmp_path / out, width=2, height=2, fps=24, protect=[str(tmp_path / "in.####.png")])
    with pytest.raises(SettingsError, match="is also an input"):
        open_sink(
            tmp_path / "in.####.png", width=2, height=2, fps=24, protect=[str(tmp_path / "in.0002.png")]
        )
    assert (tmp_path / "in.0001.png").read_bytes() == before
    # another name in the same folder is fine
    open_sink(
        tmp_path / "out.####.png", width=2, height=2, fps=24, protect=[str(tmp_path / "in.####.png")]
    ).close()


def test_exr_sequence_refuses_integer_pixel_types(tmp_path):
    with pytest.raises(SettingsError, match="EXR frames"):
        open_sink(tmp_path / "x.####.exr", width=2, height=2, fps=24, image_dtype="uint8")


def test_exr_sequence_carries_its_frame_rate(tmp_path):
    with open_sink(tmp_path / "r.####.exr", width=2, height=2, fps=Fraction(24000, 1001)) as s:
        s.write(np.zeros((2, 2, 3), np.float32), 1)
    with open_source(tmp_path / "r.####.exr") as src:
        assert src.fps_fraction == Fraction(24000, 1001)


def test_stale_frame_temps_of_dead_renders_are_removed(tmp_path):
    import subprocess
    import sys

    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True
    ).stdout.strip()
    stale = [tmp_path / f".f.{n:04d}.rainify-tmp-{dead}-0a1b2c3d.exr" for n in (3, 17)]
    keep = [
        tmp_path / f".g.0003.rainify-tmp-{dead}-0a1b2c3d.exr",
        tmp_path / f".f.0003.rainify-tmp-{os.getpid()}-0a1b2c3d.exr",
    ]
    for p in stale + keep:
        p.write_bytes(b"partial")
    open_sink(tmp_path / "f.####.exr", width=2, height=2, fps=24).close()
    assert not any(p.exists() for p in stale) and all(p.exists() for p in keep)


def test_audio_source_is_protected_too(tmp_path):
    src = tmp_path / "in.mov"
    src.write_bytes(b"pretend video")
    with pytest.raises(SettingsError, match="is also an input"):
        open_sink(src, width=2, height=2, fps=24, audio_from=src)
    assert src.read_bytes() == b"pretend video"
