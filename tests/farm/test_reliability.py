"""Issue 13: what a farm and a careless user still broke (codec/container, audio spans,
stale resumes, depth lengths, job-file paths, exposure, the streak cache folder)."""

from __future__ import annotations

import os

import pytest

from .conftest import cli, job_settings


def _main_args(scene, output, *extra):
    s = job_settings(scene, output)
    return [s["input"], "--depth", s["depth"], "--mask", s["mask"], "-o", output, "--no-progress", *extra]


@pytest.mark.parametrize(
    ("codec", "ext", "works"),
    [("prores_ks", ".mp4", ".mov"), ("ffv1", ".mov", ".mkv"), ("png", ".mkv", ".mov")],
)
def test_a_codec_the_container_cannot_hold_is_one_line_and_nothing_is_written(
    tiny_scene, tmp_path, capsys, codec, ext, works
):
    out = tmp_path / "out" / f"rain{ext}"
    code, err = cli(capsys, *_main_args(tiny_scene, out, "--codec", codec))
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"rainify: error: --codec {codec}: a {ext} file cannot hold it"), lines[0]
    assert works in lines[0]  # what would work
    assert not (tmp_path / "out").exists() or os.listdir(tmp_path / "out") == []


# ---------------------------------------------------------------- audio for a frame range
FPS = 24
SAMPLE_RATE = 48000
PACKET_SAMPLES = 480  # 10 ms PCM packets: the audio is cut to whole packets
CLICK_FRAME = 7  # the clip's frame numbers start at 1 (--start-frame 1)
CLICK_SAMPLES = 48


def _clip_with_click(path, n_frames=24):
    """64x36 H.264 at 24 fps with PCM audio: silence, and a 1 ms click where frame 7 starts."""
    import av
    import numpy as np

    n = SAMPLE_RATE * n_frames // FPS
    samples = np.zeros(n, np.int16)
    click_at = (CLICK_FRAME - 1) * SAMPLE_RATE // FPS
    samples[click_at : click_at + CLICK_SAMPLES] = 20000
    with av.open(str(path), "w") as out:
        vs = out.add_stream("libx264", rate=FPS)
        vs.width, vs.height, vs.pix_fmt = 64, 36, "yuv420p"
        a_stream = out.add_stream("pcm_s16le", rate=SAMPLE_RATE, layout="mono")
        for i in range(n_frames):
            img = np.full((36, 64, 3), 40 + 5 * i, np.uint8)
            out.mux(vs.encode(av.VideoFrame.from_ndarray(img, format="rgb24").reformat(format="yuv420p")))
        out.mux(vs.encode(None))
        for s in range(0, n, PACKET_SAMPLES):
            frame = av.AudioFrame.from_ndarray(
                samples[None, s : s + PACKET_SAMPLES], format="s16", layout="mono"
            )
            frame.sample_rate, frame.pts = SAMPLE_RATE, s
            out.mux(a_stream.encode(frame))
        out.mux(a_stream.encode(None))
    return path


def _audio_of(path):
    """(click time [s], end of the audio [s]) of a video, or None without audio."""
    import av
    import numpy as np

    with av.open(str(path)) as c:
        if not c.streams.audio:
            return None
        stream = c.streams.audio[0]
        click, end = None, 0.0
        for frame in c.decode(stream):
            t0 = float(frame.pts * frame.time_base)
            data = frame.to_ndarray().reshape(-1)
            loud = np.flatnonzero(np.abs(data.astype(np.int32)) > 10000)
            if click is None and loud.size:
                click = t0 + loud[0] / frame.sample_rate
            end = max(end, t0 + frame.samples / frame.sample_rate)
    return click, end


#: One audio packet: the cut is made at whole packets (compositor.io.VideoSink).
AUDIO_TOLERANCE_S = PACKET_SAMPLES / SAMPLE_RATE


def test_audio_of_a_frame_range_is_cut_to_it(tiny_scene, tmp_path, capsys):
    clip = _clip_with_click(tmp_path / "plate.mov")
    out = tmp_path / "rain.mov"
    s = job_settings(tiny_scene, out)
    code, err = cli(
        capsys,
        clip,
        "--depth",
        s["depth"],
        "--mask",
        s["mask"],
        "-o",
        out,
        "--no-progress",
        "--frames",
        "5-10",
    )
    assert code == 0, err
    click_s, end_s = _audio_of(out)
    # the click of frame 7 sounds at the video's 3rd frame (7 - 5 frames in), not 4 frames late
    assert abs(click_s - (CLICK_FRAME - 5) / FPS) <= AUDIO_TOLERANCE_S, click_s
    assert abs(end_s - 6 / FPS) <= AUDIO_TOLERANCE_S, end_s  # 6 frames long, not the clip's 1 s


def test_assemble_cuts_the_audio_to_the_frames(tiny_scene, tmp_path, capsys):
    clip = _clip_with_click(tmp_path / "plate.mov")
    out = tmp_path / "o.mov"
    args = ["assemble", tiny_scene["input"], "-o", out, "--audio", clip, "--no-progress", "--frames", "5-10"]
    code, err = cli(capsys, *args)
    assert code == 0, err
    click_s, end_s = _audio_of(out)
    assert abs(click_s - (CLICK_FRAME - 5) / FPS) <= AUDIO_TOLERANCE_S, click_s
    assert abs(end_s - 6 / FPS) <= AUDIO_TOLERANCE_S, end_s
    code, err = cli(capsys, *args[:-2], "--start-frame", "1001")
    assert code == 2 and "frame 1 of the sequence has no audio there" in err, err
    assert not out.exists() or _audio_of(out) is not None  # the earlier video is untouched


def test_frames_with_steps_are_written_without_audio(tiny_scene, tmp_path, capsys):
    clip = _clip_with_click(tmp_path / "plate.mov")
    out = tmp_path / "rain.mov"
    s = job_settings(tiny_scene, out)
    code, err = cli(
        capsys,
        clip,
        "--depth",
        s["depth"],
        "--mask",
        s["mask"],
        "-o",
        out,
        "--no-progress",
        "--frames",
        "1-9x2",
    )
    assert code == 0, err
    assert "rainify: warning: --frames 1-9x2 has gaps or steps: the video is written without audio" in err
    assert _audio_of(out) is None


# ---------------------------------------------------------------- a stale resume
def _same_size_edit(path, offset=-8):
    """Change one byte of a file within the same second: the size and the whole seconds of
    the mtime (all the old hash looked at) stay, only the nanoseconds move."""
    st = os.stat(path)
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x01
    path.write_bytes(bytes(data))
    mtime_ns = st.st_mtime_ns - st.st_mtime_ns % 1_000_000_000 + (st.st_mtime_ns + 1000) % 1_000_000_000
    os.utime(path, ns=(st.st_atime_ns, mtime_ns))
    assert int(os.stat(path).st_mtime) == int(st.st_mtime) and os.path.getsize(path) == st.st_size


def _edit_material(path):
    """Head-on mean droplet count +10 % (the first coefficient of mu_N)."""
    lines = path.read_text().splitlines(keepends=True)
    i = next(i for i, line in enumerate(lines) if line.startswith("mu_N = ["))
    value = float(lines[i + 1].strip().rstrip(","))
    lines[i + 1] = f"    {value * 1.1!r},\n"
    path.write_text("".join(lines))


def _job_with_material_file(tiny_scene, tmp_path):
    import shutil

    from compositor._resources import presets_dir
    from compositor.settings import RenderJob

    (tmp_path / "my_materials").mkdir()
    tarmac = tmp_path / "my_materials" / "tarmac.toml"
    shutil.copy(presets_dir("materials") / "asphalt.toml", tarmac)
    (tmp_path / "map.toml").write_text('[labels]\n0 = "none"\n1 = "my_materials/tarmac.toml"\n')
    depth, mask = tmp_path / "depth.exr", tmp_path / "mask.png"
    shutil.copy(tiny_scene["depth"], depth)
    shutil.copy(tiny_scene["mask"], mask)
    settings = job_settings(
        tiny_scene, tmp_path / "out" / "rain.####.exr", materials=str(tmp_path / "map.toml")
    )
    settings.update(depth=str(depth), mask=str(mask))
    return RenderJob.from_dict(settings), tarmac


def test_pixel_hash_follows_the_contents_of_every_input(tiny_scene, tmp_path):
    job, tarmac = _job_with_material_file(tiny_scene, tmp_path)
    h0 = job.pixel_hash()
    text = tarmac.read_text()
    _edit_material(tarmac)  # the material file the map names
    assert job.pixel_hash() != h0
    tarmac.write_text(text)
    os.utime(tarmac, ns=(1, 1))  # the same contents, another mtime: the same pixels
    assert job.pixel_hash() == h0
    for path in (tmp_path / "depth.exr", tmp_path / "mask.png"):
        before = job.pixel_hash()
        _same_size_edit(path)
        assert job.pixel_hash() != before, path.name
    assert job.replace(rain="heavy").pixel_hash() != job.pixel_hash()


def test_an_input_is_read_once_while_its_size_and_mtime_stay(tiny_scene, tmp_path, monkeypatch):
    from compositor import _inputhash

    monkeypatch.setenv("RAINIFY_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(_inputhash, "_DIGESTS", {})  # as in a fresh process
    job, _ = _job_with_material_file(tiny_scene, tmp_path)
    reads = []
    real = _inputhash._sha256_file
    monkeypatch.setattr(_inputhash, "_sha256_file", lambda p: reads.append(p) or real(p))
    job.pixel_hash()
    assert len(reads) >= 24 + 4  # the 24 plate frames, depth, mask, map, tarmac.toml
    reads.clear()
    job.pixel_hash()
    _inputhash._DIGESTS.clear()  # a new process: the digests come from the cache folder
    job.pixel_hash()
    assert reads == []


def test_a_rerun_after_editing_a_material_file_renders_again(tiny_scene, tmp_path, capsys):
    from compositor.farm.jobfile import write_job_file

    job, tarmac = _job_with_material_file(tiny_scene, tmp_path)
    job_path = tmp_path / "job.toml"
    write_job_file(job, job_path)
    code, err = cli(capsys, "render", job_path, "--frames", "1-2")
    assert code == 0 and "wrote 2 frame(s)" in err, err
    code, err = cli(capsys, "render", job_path, "--frames", "1-2")
    assert code == 0 and "wrote 0 frame(s)" in err and "2 already done" in err, err
    _edit_material(tarmac)
    code, err = cli(capsys, "render", job_path, "--frames", "1-2")
    assert code == 0 and "wrote 2 frame(s)" in err and "skipped" not in err, err


# ---------------------------------------------------------------- smaller ones
def test_a_depth_sequence_shorter_than_the_frames_is_refused_before_the_first_frame(
    tiny_scene, tmp_path, capsys
):
    import shutil

    for k in range(1, 5):  # depth for the plate's frames 1-4 only
        shutil.copy(tiny_scene["depth"], tmp_path / f"depth.{k:04d}.exr")
    out = tmp_path / "out" / "rain.####.exr"
    s = job_settings(tiny_scene, out)
    args = [
        s["input"],
        "--depth",
        tmp_path / "depth.####.exr",
        "--mask",
        s["mask"],
        "-o",
        out,
        "--no-progress",
    ]
    code, err = cli(capsys, *args, "--frames", "3-6")
    assert code == 2, err
    assert err.strip().splitlines() == [
        f"rainify: error: {tmp_path}/depth.####.exr: has 4 depth frames, for the input's frames 1-4; "
        "frames 5-6 have no depth (the input has 24 frames, 1-24)"
    ]
    assert not (tmp_path / "out").exists() or not [
        n for n in os.listdir(tmp_path / "out") if n.endswith(".exr")
    ]
    code, err = cli(capsys, *args, "--frames", "3-4")  # the frames the depth covers render
    assert code == 0 and "wrote 2 frame(s)" in err, err


def test_a_depth_sequence_too_short_is_refused_before_workers_start(tiny_scene, tmp_path, capsys):
    import shutil

    from compositor.farm.jobfile import write_job_file
    from compositor.settings import RenderJob

    for k in range(1, 5):
        shutil.copy(tiny_scene["depth"], tmp_path / f"depth.{k:04d}.exr")
    settings = job_settings(tiny_scene, tmp_path / "out" / "rain.####.exr")
    settings["depth"] = str(tmp_path / "depth.####.exr")
    job_path = tmp_path / "job.toml"
    write_job_file(RenderJob.from_dict(settings), job_path)
    code, err = cli(capsys, "render", job_path, "--frames", "1-8", "--workers", "2")
    assert code == 2 and "frames 5-8 have no depth" in err, err
    assert not (tmp_path / "out").exists()


def test_job_init_keeps_absolute_paths_so_a_moved_job_file_still_works(tiny_scene, tmp_path, capsys):
    from compositor.farm.jobfile import load_job_file

    s = job_settings(tiny_scene, tmp_path / "out" / "rain.####.exr")
    job_path = tmp_path / "a" / "job.toml"
    job_path.parent.mkdir()
    code, err = cli(
        capsys, "job", "init", s["input"], "--depth", s["depth"], "--mask", s["mask"],
        "--output", s["output"], "-o", job_path,
    )  # fmt: skip
    assert code == 0, err
    text = job_path.read_text()
    assert f'depth = "{s["depth"]}"' in text and "relative paths are relative to this file" in text
    moved = tmp_path / "elsewhere" / "deeper" / "job.toml"
    moved.parent.mkdir(parents=True)
    job_path.rename(moved)
    job = load_job_file(moved)
    assert (job.input, job.depth, job.mask, job.output) == (s["input"], s["depth"], s["mask"], s["output"])


def test_job_init_writes_relative_paths_relative_to_the_job_file(tiny_scene, tmp_path, capsys, monkeypatch):
    from compositor.farm.jobfile import load_job_file

    monkeypatch.chdir(tiny_scene["dir"])
    job_path = tmp_path / "jobs" / "job.toml"
    job_path.parent.mkdir()
    code, err = cli(capsys, "job", "init", "plate.####.png", "--depth", "depth.exr", "--output", "o.####.exr",
                    "-o", job_path)  # fmt: skip
    assert code == 0, err
    assert f'depth = "{os.path.relpath(tiny_scene["depth"], job_path.parent)}"' in job_path.read_text()
    assert load_job_file(job_path).depth == str(tiny_scene["depth"])


@pytest.mark.parametrize(("exposure", "ok"), [("0.1", False), ("0.0417", False), ("0.041666", True)])
def test_an_exposure_longer_than_a_frame_is_refused(tiny_scene, tmp_path, capsys, exposure, ok):
    out = tmp_path / "rain.####.exr"
    code, err = cli(capsys, *_main_args(tiny_scene, out, "--exposure", exposure, "--frames", "1"))
    if ok:
        assert code == 0, err
        return
    assert code == 2, err
    assert err.strip().splitlines() == [
        f"rainify: error: --exposure {float(exposure):g} s is longer than a frame (0.04167 s at 24 fps); "
        "use at most 0.04167 s (--shutter 360)"
    ]
