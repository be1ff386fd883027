"""Determinism across chunks and processes (docs/design.md §9), resume, and the local spawn backend."""

from __future__ import annotations

import os

import numpy as np

from compositor.farm.jobfile import load_job_file
from compositor.farm.local_backend import render_with_processes
from compositor.farm.manifest import FrameManifest

from .conftest import assert_same_frames, cli, frame_files, rainify, read_image, temp_files, write_job


def test_reference_has_rain_and_splashes(tiny_scene, reference):
    # Guards the invariance tests against a vacuous pass: the frames do hold streaks and splashes.
    plate = read_image(str(tiny_scene["input"]).replace("####", "0004"))
    beauty = reference["beauty"][4]
    assert max(np.abs(beauty[c] - plate[c]).max() for c in "RGB") > 0.02
    for k in range(1, 9):
        assert reference["aov"][k]["rain.A"].sum() > 1.0, k
        assert reference["aov"][k]["splash.A"].sum() > 0.05, k


def test_frames_1_8_equal_1_3_plus_4_8_in_two_other_processes(tiny_scene, reference, cache_dir, tmp_path):
    job = write_job(
        tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml", aov=str(tmp_path / "aov.####.exr")
    )
    first = rainify("render", job, "--frames", "1-3", cache=cache_dir)
    second = rainify("render", job, "--frames", "4-8", cache=cache_dir)
    assert "wrote 3 frame(s)" in first.stderr and "wrote 5 frame(s)" in second.stderr
    assert frame_files(tmp_path) == [f"rain.{k:04d}.exr" for k in range(1, 9)]
    assert_same_frames(tmp_path, reference["beauty"], range(1, 9))
    assert_same_frames(tmp_path, reference["aov"], range(1, 9), stem="aov")


def test_rerun_skips_done_frames_and_a_changed_setting_rerenders(tiny_scene, reference, tmp_path, capsys):
    job = write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml")
    code, err = cli(capsys, "render", job, "--frames", "2-3")
    assert code == 0, err
    code, err = cli(capsys, "render", job, "--frames", "1-3")
    assert code == 0 and "wrote 1 frame(s)" in err and "(2 already done, skipped)" in err
    assert_same_frames(tmp_path, reference["beauty"], range(1, 4))
    changed = write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml", rain_rate=5.0)
    code, err = cli(capsys, "render", changed, "--frames", "1")
    assert code == 0 and "wrote 1 frame(s)" in err and "skipped" not in err
    assert not np.array_equal(read_image(tmp_path / "rain.0001.exr")["R"], reference["beauty"][1]["R"])


def test_two_spawned_workers_and_a_retried_chunk_give_the_same_pixels(
    tiny_scene, reference, tmp_path, monkeypatch
):
    marker = tmp_path / "fault.marker"
    monkeypatch.setenv("RAINIFY_FARM_FAULT", f"exit:{marker}")  # the first chunk task kills its worker
    job = load_job_file(write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml"))
    result = render_with_processes(job, [1, 2, 3, 4], chunk_size=2, num_workers=2, progress=False)
    assert marker.exists() and result.retries == 1  # one worker died, its chunk was handed out again
    assert result.frames_written == [1, 2, 3, 4] and result.frames_skipped == []
    assert [c.frames for c in result.chunks] == [[1, 2], [3, 4]]
    assert os.getpid() not in {c.pid for c in result.chunks}  # rendered in other processes
    assert_same_frames(tmp_path, reference["beauty"], range(1, 5))
    assert FrameManifest(job.output).done_frames(job.pixel_hash()) == [1, 2, 3, 4]
    assert temp_files(tmp_path) == []


def test_cli_workers_need_a_sequence_output(tiny_scene, tmp_path, capsys):
    job = write_job(tiny_scene, tmp_path / "rain.mp4", tmp_path / "job.toml")
    code, err = cli(capsys, "render", job, "--workers", "2")
    assert code == 2 and "image-sequence output" in err and err.count("\n") == 1
    assert not (tmp_path / "rain.mp4").exists()


def test_cli_frames_outside_the_input(tiny_scene, tmp_path, capsys):
    job = write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml")
    for extra in ([], ["--workers", "2"], ["--backend", "ray"]):
        code, err = cli(capsys, "render", job, "--frames", "20-30", *extra)
        assert code == 2, err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert "frames 25-30 requested, outside the input's frames 1-24" in err
        assert frame_files(tmp_path) == []


def test_workers_size_their_thread_pools_to_their_share(monkeypatch):
    from compositor.farm import local_backend

    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "7")  # the user's choice wins
    for name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    local_backend._limit_threads(3)
    assert os.environ["LP_NUM_THREADS"] == "3" and os.environ["OPENBLAS_NUM_THREADS"] == "3"
    assert os.environ["OMP_NUM_THREADS"] == "7"
