"""`rainify assemble`: a finished sequence becomes a video with the plate's fps and audio."""

from __future__ import annotations

import os
from fractions import Fraction

import av
import numpy as np
import pytest

from compositor.cli import main

from .conftest import N_FRAMES


def _plate_with_audio(path, fps=25, n_frames=N_FRAMES, width=64, height=36):
    """A small H.264 + AAC video, the 'original plate' whose fps and sound must be kept."""
    with av.open(str(path), "w") as container:
        video = container.add_stream("libx264", rate=fps)
        video.width, video.height, video.pix_fmt = width, height, "yuv420p"
        audio = container.add_stream("aac", rate=48000)
        audio.layout = "mono"
        for k in range(n_frames):
            img = np.full((height, width, 3), 8 * k % 256, np.uint8)
            for packet in video.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                container.mux(packet)
        for packet in video.encode():
            container.mux(packet)
        t = np.arange(int(48000 * n_frames / fps)) / 48000.0
        samples = (0.3 * np.sin(2 * np.pi * 440.0 * t)).astype(np.float32)
        for start in range(0, len(samples), 1024):
            frame = av.AudioFrame.from_ndarray(
                samples[None, start : start + 1024], format="flt", layout="mono"
            )
            frame.sample_rate = 48000
            for packet in audio.encode(frame):
                container.mux(packet)
        for packet in audio.encode():
            container.mux(packet)
    return path


def _probe(path):
    with av.open(str(path)) as container:
        video = container.streams.video[0]
        n = sum(1 for _ in container.decode(video=0))
        return Fraction(video.average_rate), n, len(container.streams.audio), (video.width, video.height)


def test_keeps_fps_and_audio_of_the_plate(tiny_scene, tmp_path, capsys):
    plate = _plate_with_audio(tmp_path / "plate.mp4", fps=25)
    out = tmp_path / "rain.mp4"
    code = main(
        ["assemble", str(tiny_scene["input"]), "-o", str(out), "--audio", str(plate), "--no-progress"]
    )
    assert code == 0, capsys.readouterr().err
    fps, n, n_audio, size = _probe(out)
    assert fps == 25 and n == N_FRAMES and n_audio == 1 and size == (64, 36)
    assert not [f for f in os.listdir(tmp_path) if "rainify-tmp" in f]


def test_fps_flag_and_frame_subset(tiny_scene, tmp_path, capsys):
    out = tmp_path / "rain.mov"
    code = main(
        [
            "assemble",
            str(tiny_scene["input"]),
            "-o",
            str(out),
            "--fps",
            "29.97",
            "--frames",
            "3-10",
            "--no-progress",
        ]
    )
    assert code == 0, capsys.readouterr().err
    fps, n, n_audio, _ = _probe(out)
    assert fps == Fraction(30000, 1001) and n == 8 and n_audio == 0


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["{dir}/nothing.####.png", "-o", "{dir}/o.mp4"], "nothing.####.png"),
        (["{dir}/plate.####.png", "-o", "{dir}/o.####.png"], "not an image sequence"),
        (["{dir}/plate.0001.png", "-o", "{dir}/o.mp4"], "not an image-sequence pattern"),
        (["{dir}/plate.####.png", "-o", "{dir}/o.mp4", "--frames", "20-40"], "requested"),
        (["{dir}/plate.####.png", "-o", "{dir}/o.mp4", "--fps", "0"], "--fps"),
        (["{dir}/plate.####.png", "-o", "{dir}/o.mp4", "--audio", "{dir}/plate.####.png"], "has no audio"),
    ],
)
def test_bad_assemble_requests_are_one_line_errors(tiny_scene, capsys, args, fragment):
    folder = str(tiny_scene["dir"])
    before = sorted(os.listdir(folder))
    code = main(["assemble", *[a.format(dir=folder) for a in args], "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert fragment in err and err.count("\n") == 1 and "Traceback" not in err
    assert sorted(os.listdir(folder)) == before  # no output, inputs untouched


def test_fps_other_than_the_audio_plate_rate_is_refused(tiny_scene, tmp_path, capsys):
    """The sound is muxed as it is: at another video rate frame k's sound would play at
    another frame (at 30 fps over a 25 fps plate, 0.2 s late per second). The plate's own rate
    given as --fps is fine."""
    plate = _plate_with_audio(tmp_path / "plate.mp4", fps=25)
    before = sorted(os.listdir(tmp_path))
    args = ["assemble", str(tiny_scene["input"]), "-o", str(tmp_path / "o.mp4"), "--audio", str(plate)]
    code = main([*args, "--fps", "30", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "--fps 30" in err and "plate.mp4" in err and err.count("\n") == 1 and "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == before
    assert main([*args, "--fps", "25", "--no-progress"]) == 0, capsys.readouterr().err
    fps, n, n_audio, _ = _probe(tmp_path / "o.mp4")
    assert fps == 25 and n == N_FRAMES and n_audio == 1
