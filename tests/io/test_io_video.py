"""Video in and out through PyAV: fps, size, frame count, audio, odd sizes, streaming."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tracemalloc
from fractions import Fraction

import av
import numpy as np
import pytest
from io_helpers import assert_one_line_naming, frame_codes, index_of_frame, make_clip

from compositor.errors import InputError, SettingsError
from compositor.io import (
    VideoSink,
    VideoSource,
    linear_to_srgb,
    open_sink,
    open_source,
    srgb_to_linear,
)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _audio_packets(path) -> list[tuple[int, bytes]]:
    with av.open(str(path)) as c:
        s = c.streams.audio[0]
        return [(p.pts, bytes(p)) for p in c.demux(s) if p.size]


def test_source_reports_clip_properties(clip_with_audio):
    with open_source(clip_with_audio) as src:
        assert isinstance(src, VideoSource)
        assert (src.width, src.height, src.n_frames) == (32, 18, 8)
        assert src.fps_fraction == Fraction(24) and src.fps == 24.0
        assert src.has_audio and src.frame_numbers is None and src.transfer == "srgb"
        frame = src.read(0)
        assert frame.shape == (18, 32, 3) and frame.dtype == np.float32


def test_frames_decode_to_linear_with_the_srgb_curve(tmp_path):
    # lossless H.264 (crf 0, 4:4:4): only the 8-bit RGB <-> limited-range YUV matrix rounds
    path = tmp_path / "444.mp4"
    make_clip(path, pix_fmt="yuv444p", audio=None)
    with open_source(path) as src:
        for i, frame in src.iter_frames():
            codes = frame_codes(i, 32, 18).astype(np.float32)
            np.testing.assert_allclose(frame, srgb_to_linear(np.clip(codes / 255, 0, 1)), atol=0.02)
            code_error = np.abs(linear_to_srgb(frame) * 255 - codes).max()
            assert code_error <= 2.5, (i, code_error)
            assert index_of_frame(frame) == i


def test_untagged_sd_video_is_decoded_with_the_bt601_matrix(tmp_path):
    from compositor.io._video import _matrix_of

    class Untagged:
        colorspace, height = 2, 480

    class TaggedHD:
        colorspace, height = 5, 1080

    assert _matrix_of(Untagged) == "ITU601"
    Untagged.height = 1080
    assert _matrix_of(Untagged) == "ITU709"
    assert _matrix_of(TaggedHD) == "ITU601"


def test_random_access_matches_sequential_decode(tmp_path):
    path = tmp_path / "gop.mp4"
    make_clip(path, n_frames=10, gop=3, audio=None)
    with open_source(path) as src:
        sequential = [f for _, f in src.iter_frames()]
    with open_source(path) as src:
        for i in [7, 2, 9, 0, 5, 6, 3]:  # back and forth, across key frames
            np.testing.assert_array_equal(src.read(i), sequential[i])


def test_seeking_far_ahead_and_back_in_a_longer_video(tmp_path):
    path = tmp_path / "long.mkv"
    make_clip(path, n_frames=72, gop=10, audio=None)  # 3 s: jumps > 2 s seek
    with open_source(path) as src:
        for i in [60, 5, 71, 30, 31, 0, 70]:
            assert index_of_frame(src.read(i)) == i


def test_roundtrip_keeps_fps_size_count_and_audio(clip_with_audio, tmp_path):
    out = tmp_path / "out.mp4"
    with open_source(clip_with_audio) as src:
        with open_sink(
            out,
            width=src.width,
            height=src.height,
            fps=src.fps_fraction,
            audio_from=clip_with_audio,
            protect=[clip_with_audio],
        ) as sink:
            for i, frame in src.iter_frames():
                sink.write(frame, i + 1)
    assert sink.written == [str(out)]
    with open_source(out) as back:
        assert (back.width, back.height, back.n_frames) == (32, 18, 8)
        assert back.fps_fraction == Fraction(24) and back.has_audio
        for i, frame in back.iter_frames():
            assert index_of_frame(frame) == i
    # the audio is remuxed, not re-encoded: the very same packets
    assert _audio_packets(out) == _audio_packets(clip_with_audio)
    with av.open(str(out)) as c:
        v = c.streams.video[0]
        assert v.codec_context.name == "h264" and v.codec_context.pix_fmt == "yuv420p"


@pytest.mark.parametrize("fps", [Fraction(24000, 1001), Fraction(25), Fraction(30000, 1001)])
def test_exact_frame_rate_is_kept(tmp_path, fps):
    out = tmp_path / "rate.mp4"
    with open_sink(out, width=16, height=8, fps=fps) as sink:
        for i in range(3):
            sink.write(np.full((8, 16, 3), 0.1 * i, np.float32), i)
    with open_source(out) as back:
        assert back.fps_fraction == fps and back.n_frames == 3


def test_odd_size_roundtrip_uses_yuv444_and_keeps_everything(odd_clip, tmp_path):
    out = tmp_path / "odd_out.mp4"
    with open_source(odd_clip) as src:
        assert (src.width, src.height) == (33, 19)
        with open_sink(out, width=33, height=19, fps=src.fps_fraction, audio_from=odd_clip) as sink:
            for i, frame in src.iter_frames():
                sink.write(frame, i)
    assert sink.pix_fmt == "yuv444p"
    with open_source(out) as back:
        assert (back.width, back.height, back.n_frames) == (33, 19, 8)
        assert back.fps_fraction == Fraction(24000, 1001) and back.has_audio


def test_odd_size_refuses_explicit_yuv420p(tmp_path):
    with pytest.raises(SettingsError, match="even frame size"):
        open_sink(tmp_path / "o.mp4", width=33, height=19, fps=24, pix_fmt="yuv420p")
    assert os.listdir(tmp_path) == []


def test_lossless_settings_roundtrip_frames_closely(tmp_path):
    rng = np.random.default_rng(3)
    frames = [rng.uniform(0.0, 1.0, (18, 32, 3)).astype(np.float32) for _ in range(3)]
    out = tmp_path / "lossless.mkv"
    with open_sink(out, width=32, height=18, fps=24, crf=0, pix_fmt="yuv444p") as sink:
        for i, f in enumerate(frames):
            sink.write(f, i)
    with open_source(out) as back:
        assert back.n_frames == 3  # Matroska has no frame count: counted from packets
        for i, f in back.iter_frames():
            # 8-bit sRGB quantisation + YUV matrix rounding only
            err = np.abs(linear_to_srgb(f) - linear_to_srgb(frames[i])).max() * 255
            assert err <= 3.0, err


def test_rec709_transfer_roundtrip_and_tag(tmp_path):
    out = tmp_path / "r709.mov"
    frame = np.full((8, 16, 3), 0.18, np.float32)
    with open_sink(out, width=16, height=8, fps=24, transfer="rec709", crf=0) as sink:
        sink.write(frame, 1)
    with av.open(str(out)) as c:
        assert c.streams.video[0].codec_context.color_trc == 1  # BT.709
    with open_source(out, transfer="rec709") as back:
        np.testing.assert_allclose(back.read(0), frame, rtol=0.03)
    with open_source(out) as back_srgb:  # decoding with the wrong curve is visibly off
        assert abs(float(back_srgb.read(0).mean()) - 0.18) > 0.01


def test_audio_that_the_container_cannot_hold_is_reencoded(tmp_path):
    src_path = tmp_path / "mulaw.mov"
    make_clip(src_path, audio="pcm_mulaw", sample_rate=8000)
    out = tmp_path / "out.mp4"
    with (
        open_source(src_path) as src,
        open_sink(out, width=32, height=18, fps=src.fps_fraction, audio_from=src_path) as sink,
    ):
        for i, frame in src.iter_frames():
            sink.write(frame, i)
    with av.open(str(out)) as c:
        a = c.streams.audio[0]
        assert a.codec_context.name == "aac"
        duration_s = float(c.duration) / av.time_base
    assert duration_s == pytest.approx(8 / 24, abs=0.15)


def test_rgba_frames_are_written_over_black(tmp_path):
    out = tmp_path / "rgba.mp4"
    rgba = np.zeros((8, 16, 4), np.float32)
    rgba[..., :3] = 0.25
    rgba[..., 3] = 0.5
    with open_sink(out, width=16, height=8, fps=24, crf=0) as sink:
        sink.write(rgba, 1)
    with open_source(out) as back:
        np.testing.assert_allclose(back.read(0), 0.25, rtol=0.04)


def test_exception_inside_with_removes_the_half_written_video(tmp_path):
    out = tmp_path / "sub" / "out.mp4"
    with pytest.raises(RuntimeError, match="boom"), open_sink(out, width=16, height=8, fps=24) as sink:
        sink.write(np.zeros((8, 16, 3), np.float32), 1)
        raise RuntimeError("boom")
    assert not out.exists()
    assert not (tmp_path / "sub").exists()  # the folder it created is removed again


def test_abort_keeps_an_existing_output_untouched(tmp_path):
    out = tmp_path / "out.mp4"
    out.write_bytes(b"previous render")
    sink = open_sink(out, width=16, height=8, fps=24)
    sink.write(np.zeros((8, 16, 3), np.float32), 1)
    sink.abort()
    assert out.read_bytes() == b"previous render"
    assert sorted(os.listdir(tmp_path)) == ["out.mp4"]


def test_closing_without_frames_leaves_nothing(tmp_path):
    sink = open_sink(tmp_path / "none.mp4", width=16, height=8, fps=24)
    with pytest.raises(SettingsError, match="no frames"):
        sink.close()
    assert os.listdir(tmp_path) == []


def test_output_equal_to_input_is_refused_and_input_untouched(clip_with_audio, tmp_path):
    before = clip_with_audio.read_bytes()
    for out in [clip_with_audio, os.path.relpath(clip_with_audio)]:
        with pytest.raises(SettingsError, match="is also an input"):
            open_sink(out, width=32, height=18, fps=24, protect=[clip_with_audio])
    link = tmp_path / "link.mp4"
    link.symlink_to(clip_with_audio)
    with pytest.raises(SettingsError, match="is also an input"):
        open_sink(link, width=32, height=18, fps=24, protect=[str(clip_with_audio)])
    assert clip_with_audio.read_bytes() == before


def test_wrong_frame_shape_is_a_programming_error(tmp_path):
    with open_sink(tmp_path / "o.mp4", width=16, height=8, fps=24) as sink:
        sink.write(np.zeros((8, 16, 3), np.float32), 0)
        with pytest.raises(ValueError, match=r"\(8, 16, 3\|4\)"):
            sink.write(np.zeros((9, 16, 3), np.float32), 1)


def test_decoding_streams_without_holding_frames(tmp_path):
    path = tmp_path / "long.mp4"
    make_clip(path, width=64, height=64, n_frames=48, audio=None)
    frame_bytes = 64 * 64 * 3 * 4
    with open_source(path) as src:
        src.read(0)
        tracemalloc.start()
        for _, frame in src.iter_frames():
            del frame
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    # a handful of frame-sized temporaries, nothing like 48 frames
    assert peak < 8 * frame_bytes, peak / frame_bytes


def test_encoding_streams_without_holding_frames(tmp_path):
    frame = np.full((64, 64, 3), 0.3, np.float32)
    frame_bytes = frame.nbytes
    with open_sink(tmp_path / "long.mp4", width=64, height=64, fps=24) as sink:
        sink.write(frame, 0)
        tracemalloc.start()
        for i in range(1, 48):
            sink.write(frame, i)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert peak < 8 * frame_bytes, peak / frame_bytes


def test_a_full_disk_leaves_no_video_behind(tmp_path):
    """Simulated with RLIMIT_FSIZE in a child process: writes fail part-way (EFBIG)."""
    script = textwrap.dedent(
        f"""
        import resource, signal, sys
        import numpy as np
        sys.path.insert(0, {ROOT!r})
        from compositor.errors import InputError
        from compositor.io import open_sink
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
        rng = np.random.default_rng(0)
        try:
            with open_sink({str(tmp_path / "full.mp4")!r}, width=64, height=64, fps=24,
                           crf=0) as sink:
                for i in range(200):
                    sink.write(rng.random((64, 64, 3), dtype=np.float32), i)
        except InputError as exc:
            print("ERR", exc)
            sys.exit(3)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    line = proc.stdout.strip().splitlines()[-1]
    assert "full.mp4" in line and "cannot write video" in line
    assert os.listdir(tmp_path) == []


# ---- bad input: each is one line naming the file --------------------------------------


def test_missing_video(tmp_path):
    path = tmp_path / "nope.mp4"
    with pytest.raises(InputError, match="not found") as e:
        open_source(path)
    assert_one_line_naming(e, path)


def test_empty_video(tmp_path):
    path = tmp_path / "empty.mp4"
    path.write_bytes(b"")
    with pytest.raises(InputError, match="empty") as e:
        open_source(path)
    assert_one_line_naming(e, path)


def test_corrupt_video(tmp_path):
    path = tmp_path / "junk.mov"
    path.write_bytes(b"this is not a video at all " * 40)
    with pytest.raises(InputError, match="cannot read video") as e:
        open_source(path)
    assert_one_line_naming(e, path)


def test_truncated_video(clip_with_audio, tmp_path):
    path = tmp_path / "cut.mp4"
    path.write_bytes(clip_with_audio.read_bytes()[:900])
    with pytest.raises(InputError) as e:
        src = open_source(path)
        for _ in src.iter_frames():
            pass
    assert_one_line_naming(e, path)


def test_audio_only_file_has_no_video_stream(tmp_path):
    path = tmp_path / "sound.m4a"
    with av.open(str(path), "w") as out:
        s = out.add_stream("aac", rate=48000, layout="mono")
        frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp", layout="mono")
        frame.sample_rate, frame.pts = 48000, 0
        out.mux(s.encode(frame))
        out.mux(s.encode(None))
    with pytest.raises(InputError, match="no video stream") as e:
        open_source(path)
    assert_one_line_naming(e, path)


def test_video_with_zero_frames(tmp_path):
    path = tmp_path / "zero.mkv"
    with av.open(str(path), "w") as out:
        s = out.add_stream("libx264", rate=24)
        s.width, s.height, s.pix_fmt = 16, 8, "yuv420p"
        out.mux(s.encode(None))
    with pytest.raises(InputError, match="zero") as e:
        open_source(path)
    assert_one_line_naming(e, path)


def test_folder_instead_of_video(tmp_path):
    with pytest.raises(InputError, match="is a folder") as e:
        open_source(tmp_path)
    assert_one_line_naming(e, tmp_path)


def test_unreadable_video(clip_with_audio, monkeypatch):
    # the tests run as root, where chmod 000 does not stop reading; deny via os.access
    real_access = os.access
    monkeypatch.setattr(
        os,
        "access",
        lambda p, mode, **kw: False if str(p) == str(clip_with_audio) else real_access(p, mode, **kw),
    )
    with pytest.raises(InputError, match="not readable") as e:
        open_source(clip_with_audio)
    assert_one_line_naming(e, clip_with_audio)


def test_frame_index_outside_the_video(clip_with_audio):
    with open_source(clip_with_audio) as src, pytest.raises(SettingsError, match="outside"):
        src.read(8)


def test_output_folder_that_is_a_file(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(InputError, match="not a folder") as e:
        open_sink(blocker / "out.mp4", width=16, height=8, fps=24)
    assert_one_line_naming(e, blocker / "out.mp4")


def test_unknown_codec_and_container(tmp_path):
    with pytest.raises(SettingsError, match="unknown video encoder"):
        open_sink(tmp_path / "o.mp4", width=16, height=8, fps=24, codec="nonsense264")
    with pytest.raises(SettingsError, match="cannot write this kind of file"):
        open_sink(tmp_path / "o.notacontainer", width=16, height=8, fps=24)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("fps", [0, -24, float("nan"), "fast"])
def test_bad_frame_rate(tmp_path, fps):
    with pytest.raises(SettingsError, match="frame rate"):
        open_sink(tmp_path / "o.mp4", width=16, height=8, fps=fps)


def test_video_sink_class_is_what_open_sink_returns(tmp_path):
    sink = open_sink(tmp_path / "o.mov", width=16, height=8, fps=24)
    assert isinstance(sink, VideoSink)
    sink.abort()
    assert os.listdir(tmp_path) == []


def test_audio_span_copies_only_that_part_moved_to_zero(tmp_path):
    src_path = tmp_path / "long.mp4"
    make_clip(src_path, n_frames=24, audio="aac")  # 1 s of video and audio
    out = tmp_path / "part.mp4"
    with (
        open_source(src_path) as src,
        open_sink(out, width=32, height=18, fps=24, audio_from=src_path, audio_span_s=(0.5, 0.75)) as sink,
    ):
        for i in range(12, 18):
            sink.write(src.read(i), i)
    source = {payload: pts for pts, payload in _audio_packets(src_path)}
    copied = _audio_packets(out)
    assert copied and all(payload in source for _, payload in copied)  # remuxed, not re-encoded
    starts_s = [source[payload] / 48000 for _, payload in copied]
    assert min(starts_s) >= 0.5 - 1e-9 and max(starts_s) < 0.75
    assert len(copied) == sum(1 for t in source.values() if 0.5 <= t / 48000 < 0.75)
    assert copied[0][0] == source[copied[0][1]] - 24000  # moved earlier by 0.5 s
    with pytest.raises(SettingsError, match="audio span"):
        open_sink(
            tmp_path / "x.mp4", width=32, height=18, fps=24, audio_from=src_path, audio_span_s=(0.5, 0.2)
        )


def test_stale_temp_files_of_dead_renders_are_removed(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True
    )
    stale = tmp_path / f".out.rainify-tmp-{dead.stdout.strip()}-0123abcd.mp4"
    live = tmp_path / f".out.rainify-tmp-{os.getpid()}-89abcdef.mp4"
    other = tmp_path / ".other.rainify-tmp-1-0123abcd.mp4"
    for p in (stale, live, other):
        p.write_bytes(b"partial")
    sink = open_sink(tmp_path / "out.mp4", width=16, height=8, fps=24)
    sink.write(np.zeros((8, 16, 3), np.float32), 1)
    sink.close()
    assert not stale.exists() and live.exists() and other.exists()


def test_output_folder_that_is_not_writable(tmp_path, monkeypatch):
    import compositor.io._paths as paths

    def denied(folder):
        raise PermissionError(13, "Permission denied")

    # as root, chmod cannot make a folder unwritable; the probe write is what fails
    monkeypatch.setattr(paths, "_mkstemp_in", denied)
    target = tmp_path / "out.mp4"
    with pytest.raises(InputError, match="is not writable") as e:
        open_sink(target, width=16, height=8, fps=24)
    assert_one_line_naming(e, target)
    with pytest.raises(InputError, match="is not writable"):
        open_sink(tmp_path / "new" / "f.####.exr", width=16, height=8, fps=24)
    assert os.listdir(tmp_path) == []  # the folder it had created is gone again


def test_ctrl_c_while_writing_removes_the_half_written_video(tmp_path):
    out = tmp_path / "out.mp4"
    with pytest.raises(KeyboardInterrupt), open_sink(out, width=16, height=8, fps=24) as sink:
        for i in range(3):
            sink.write(np.zeros((8, 16, 3), np.float32), i)
        raise KeyboardInterrupt
    assert os.listdir(tmp_path) == []


def test_a_full_disk_leaves_no_sequence_frame_half_written(tmp_path):
    """RLIMIT_FSIZE again: the first frames fit, a later one does not."""
    script = textwrap.dedent(
        f"""
        import resource, signal, sys
        import numpy as np
        sys.path.insert(0, {ROOT!r})
        from compositor.errors import InputError
        from compositor.io import open_sink
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        rng = np.random.default_rng(0)
        small = np.full((64, 64, 3), 0.5, np.float32)       # compresses to almost nothing
        noisy = rng.random((64, 64, 3), dtype=np.float32)   # ~100 kB as float EXR
        try:
            with open_sink({str(tmp_path / "f.####.exr")!r}, width=64, height=64, fps=24,
                           image_dtype="float") as sink:
                sink.write(small, 1)
                resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
                sink.write(noisy, 2)
        except InputError as exc:
            print("ERR", exc)
            sys.exit(3)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    line = proc.stdout.strip().splitlines()[-1]
    assert "f.0002.exr" in line and "cannot write" in line, line
    assert os.listdir(tmp_path) == ["f.0001.exr"]  # the finished frame stays, nothing else


def test_reading_after_close_is_a_programming_error(clip_with_audio):
    src = open_source(clip_with_audio)
    src.close()
    src.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        src.read(0)


def test_10_bit_video_out_and_in_keeps_more_than_8_bits(tmp_path):
    out = tmp_path / "deep.mov"
    ramp = np.linspace(0.0, 1.0, 64, dtype=np.float32)
    frame = np.repeat(np.repeat(ramp[None, :, None], 8, axis=0), 3, axis=2)
    with open_sink(out, width=64, height=8, fps=24, crf=0, pix_fmt="yuv444p10le") as sink:
        sink.write(frame, 1)
    with av.open(str(out)) as c:
        assert c.streams.video[0].codec_context.pix_fmt == "yuv444p10le"
    with open_source(out) as back:
        got = linear_to_srgb(back.read(0))
    err_codes_10bit = np.abs(got - linear_to_srgb(frame)).max() * 1023
    assert err_codes_10bit < 3.0, err_codes_10bit  # an 8-bit path would be ~2 codes of 255


def test_avi_frame_count_comes_from_packets_not_the_header(clip_with_audio, tmp_path):
    # with AAC's negative-time priming packet, the AVI muxer shifts the video by one time
    # slot and its header then counts 9 slots for 8 frames
    out = tmp_path / "legacy.avi"
    with (
        open_source(clip_with_audio) as src,
        open_sink(out, width=32, height=18, fps=24, codec="mpeg4", audio_from=clip_with_audio) as sink,
    ):
        for i, frame in src.iter_frames():
            sink.write(frame, i)
    with av.open(str(out)) as c:
        header_count = c.streams.video[0].frames
    with open_source(out) as back:
        assert back.n_frames == 8, header_count
        frames = [f for _, f in back.iter_frames()]  # every index decodes
    assert len(frames) == 8


def test_x264_gets_the_shorter_lookahead_and_codes_go_in_as_they_are(tmp_path):
    from compositor.io._video import X264_RC_LOOKAHEAD

    out = tmp_path / "codes.mp4"
    codes = np.zeros((8, 16, 3), np.uint8)
    codes[:, :8] = (200, 30, 90)
    with open_sink(out, width=16, height=8, fps=24, crf=18, pix_fmt="yuv444p") as sink:
        assert sink.code_dtype == np.uint8
        for _ in range(3):
            sink.write_codes(codes)
        with pytest.raises(SettingsError, match="uint8"):
            sink.write_codes(codes.astype(np.uint16))
    # x264 writes its settings into the stream
    assert f"rc_lookahead={X264_RC_LOOKAHEAD} ".encode() in out.read_bytes()
    with open_source(out) as src:
        assert src.has_codes
        back = src.read_codes(1)
    err = np.abs(back.astype(int) - codes.astype(int))
    assert err[:, :6].max() <= 3 and err[:, 10:].max() <= 3  # two flat colours (crf 18, 4:4:4)


# ---------------------------------------------------------------- encoders with rules of their own
def _flat_codes_video(path, codec, width, height, code):
    """A 3-frame video of one flat sRGB code value (R = G = B), through ``VideoSink``."""
    sink = VideoSink(path, width=width, height=height, fps=Fraction(24), codec=codec, crf=None)
    for _ in range(3):
        sink.write_codes(np.full((height, width, 3), code, np.uint8))
    sink.close()


def _decoded_by_opencv(path) -> np.ndarray:
    """The first frame as OpenCV's own FFmpeg decodes it (BGR uint8): a reader independent of
    PyAV's and of rainify's range handling."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    ok, frame = cap.read()
    cap.release()
    assert ok, path
    return frame


def test_mjpeg_is_written_full_range_and_decodes_to_the_codes_given(tmp_path):
    # FFmpeg's mjpeg refuses limited-range YUV; written full range and tagged so, a flat code
    # 200 decodes to 200 (JPEG quality rounds by a code or two). Read as limited range it
    # would come back as 16 + 200 * 219 / 255 = 188 (or 214 the other way): 12 codes off.
    path = tmp_path / "m.mov"
    _flat_codes_video(path, "mjpeg", 64, 48, 200)
    with av.open(str(path)) as c:
        assert c.streams.video[0].codec_context.color_range == 2  # AVCOL_RANGE_JPEG
    decoded = _decoded_by_opencv(path).astype(float)
    assert abs(decoded.mean() - 200) <= 2.0, decoded.mean()


def test_dnxhd_takes_any_frame_size_from_256x120_through_dnxhr(tmp_path):
    # DNxHD's fixed profiles take only a few size/bitrate pairs; rainify asks for DNxHR HQ
    # (8-bit 4:2:2) when the pixel format is yuv422p, which any size from 256x120 fits
    path = tmp_path / "d.mov"
    _flat_codes_video(path, "dnxhd", 320, 240, 120)
    with av.open(str(path)) as c:
        cc = c.streams.video[0].codec_context
        assert (cc.width, cc.height, cc.format.name) == (320, 240, "yuv422p")
        assert cc.profile == "DNXHR HQ", cc.profile
    decoded = _decoded_by_opencv(path).astype(float)
    assert abs(decoded.mean() - 120) <= 2.0, decoded.mean()


def test_a_frame_size_the_encoder_refuses_is_one_line_before_any_frame(tmp_path):
    path = tmp_path / "out" / "small.mov"
    with pytest.raises(SettingsError) as info:
        VideoSink(path, width=160, height=90, fps=Fraction(24), codec="dnxhd", crf=None)
    message = str(info.value)
    assert "\n" not in message and message.startswith("--codec dnxhd: FFmpeg cannot encode a 160x90")
    assert "at least 256x120" in message  # FFmpeg's own reason
    assert not (tmp_path / "out").exists() or os.listdir(tmp_path / "out") == []
