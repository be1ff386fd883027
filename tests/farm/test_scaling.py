"""The scaling helper the benchmark calls: frames/s for 1 and 2 workers and the speed-up."""

from __future__ import annotations

import os

import pytest

from compositor.farm.jobfile import load_job_file
from compositor.farm.scaling import measure_scaling

from .conftest import write_job


def test_measure_scaling_reports_every_worker_count(tiny_scene, reference, tmp_path):
    job = load_job_file(write_job(tiny_scene, tmp_path / "never.mp4", tmp_path / "job.toml"))
    report = measure_scaling(job, [1, 2], workers=(1, 2))
    assert report["n_frames"] == 2 and report["cpu_count"] == os.cpu_count()
    assert [r["workers"] for r in report["runs"]] == [1, 2]
    for run in report["runs"]:
        assert run["seconds"] > 0
        assert run["frames_per_s"] == pytest.approx(2 / run["seconds"])
    assert report["runs"][0]["speedup"] == 1.0
    assert report["runs"][1]["speedup"] == pytest.approx(
        report["runs"][1]["frames_per_s"] / report["runs"][0]["frames_per_s"]
    )
    assert not (tmp_path / "never.mp4").exists()  # rendered into temporary folders only
    assert sorted(os.listdir(tmp_path)) == ["job.toml"]
