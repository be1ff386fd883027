"""Determinism across chunks and processes (DESIGN §9), and the local spawn backend."""

from __future__ import annotations

import os

import numpy as np

from compositor.farm.jobfile import load_job_file
from compositor.farm.local_backend import render_with_processes
from compositor.farm.manifest import FrameManifest

from .conftest import assert_same_frames, frame_files, rainify, read_image, temp_files, write_job


def test_reference_has_rain_and_splashes(tiny_scene, reference):
    # Guards the invariance tests against a vacuous pass: the frames do hold streaks and splashes.
    plate = read_image(str(tiny_scene["input"]).replace("####", "0004"))
    beauty = reference["beauty"][4]
    assert max(np.abs(beauty[c] - plate[c]).max() for c in "RGB") > 0.02
    rain_alpha = sum(reference["aov"][k]["rain.A"].sum() for k in range(1, 9))
    splash_alpha = sum(reference["aov"][k]["splash.A"].sum() for k in range(1, 9))
    assert rain_alpha > 0.5, rain_alpha
    assert splash_alpha > 0.05, splash_alpha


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


def test_rerun_skips_done_frames_and_a_changed_setting_rerenders(tiny_scene, reference, cache_dir, tmp_path):
    job = write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml")
    rainify("render", job, "--frames", "1-4", cache=cache_dir)
    again = rainify("render", job, "--frames", "1-6", cache=cache_dir)
    assert "wrote 2 frame(s)" in again.stderr and "(4 already done, skipped)" in again.stderr
    assert_same_frames(tmp_path, reference["beauty"], range(1, 7))
    changed = write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml", rain_rate=5.0)
    third = rainify("render", changed, "--frames", "1-2", cache=cache_dir)
    assert "wrote 2 frame(s)" in third.stderr and "skipped" not in third.stderr
    assert not np.array_equal(read_image(tmp_path / "rain.0001.exr")["R"], reference["beauty"][1]["R"])


def test_local_backend_two_spawned_workers(tiny_scene, reference, cache_dir, tmp_path, monkeypatch):
    job = load_job_file(write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml"))
    result = render_with_processes(job, list(range(1, 9)), chunk_size=3, num_workers=2, progress=False)
    assert result.frames_written == list(range(1, 9)) and result.frames_skipped == []
    assert [c.frames for c in result.chunks] == [[1, 2, 3], [4, 5, 6], [7, 8]]
    pids = {c.pid for c in result.chunks}
    assert os.getpid() not in pids and len(pids) == 2  # other processes, both workers used
    assert_same_frames(tmp_path, reference["beauty"], range(1, 9))
    manifest = FrameManifest(job.output)
    assert manifest.done_frames(job.pixel_hash()) == list(range(1, 9))
    assert temp_files(tmp_path) == []


def test_local_backend_retries_a_chunk_whose_worker_died(
    tiny_scene, reference, cache_dir, tmp_path, monkeypatch
):
    marker = tmp_path / "fault.marker"
    monkeypatch.setenv("RAINIFY_FARM_FAULT", f"exit:{marker}")  # the first chunk task kills its worker
    job = load_job_file(write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml"))
    result = render_with_processes(job, list(range(1, 9)), chunk_size=4, num_workers=2, progress=False)
    assert marker.exists() and result.retries == 1
    assert result.frames_written == list(range(1, 9))
    assert_same_frames(tmp_path, reference["beauty"], range(1, 9))


def test_cli_workers_need_a_sequence_output(tiny_scene, cache_dir, tmp_path):
    job = write_job(tiny_scene, tmp_path / "rain.mp4", tmp_path / "job.toml")
    proc = rainify("render", job, "--workers", "2", cache=cache_dir, check=False)
    assert proc.returncode == 2 and "image-sequence output" in proc.stderr
    assert not (tmp_path / "rain.mp4").exists()


def test_cli_frames_outside_the_input(tiny_scene, cache_dir, tmp_path):
    job = write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml")
    for extra in ([], ["--workers", "2"]):
        proc = rainify("render", job, "--frames", "20-30", *extra, cache=cache_dir, check=False)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert "frames 25-30 requested but it has frames 1-24" in proc.stderr
        assert frame_files(tmp_path) == []
