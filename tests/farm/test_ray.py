"""The Ray backend against a local 2-CPU Ray instance started by the test.

Needs the ``ray`` extra (CI installs ``.[test,ray]``); not skipped when it is missing.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import ray

from compositor.farm.jobfile import load_job_file
from compositor.farm.ray_backend import render_with_ray

from .conftest import REPO, assert_same_frames, subprocess_env, temp_files, write_job

pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def local_ray(cache_dir, tmp_path_factory):
    marker = tmp_path_factory.mktemp("ray_fault") / "fault.marker"
    # The first task raises once (fault injection); Ray must retry it.
    env = {"RAINIFY_FARM_FAULT": f"raise:{marker}", "PYTHONPATH": str(REPO)}
    if cache_dir is not None:
        env["RAINIFY_CACHE"] = str(cache_dir)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    try:
        yield marker
    finally:
        ray.shutdown()


def test_ray_chunks_give_the_local_pixels_and_a_failed_task_is_retried(
    tiny_scene, reference, tmp_path, local_ray
):
    out = tmp_path / "out"
    job = load_job_file(write_job(tiny_scene, out / "rain.####.exr", tmp_path / "job.toml"))
    result = render_with_ray(
        job, list(range(1, 9)), chunk_size=3, num_workers=2, max_retries=2, progress=False
    )
    assert local_ray.exists()  # one task did fail once ...
    assert result.frames_written == list(range(1, 9))  # ... and was retried
    assert [c.frames for c in result.chunks] == [[1, 2, 3], [4, 5, 6], [7, 8]]
    assert os.getpid() not in {c.pid for c in result.chunks}  # rendered in Ray worker processes
    assert_same_frames(out, reference["beauty"], range(1, 9))
    assert temp_files(out) == []
    again = render_with_ray(job, list(range(1, 9)), chunk_size=4, progress=False)
    assert again.frames_written == [] and again.frames_skipped == list(range(1, 9))


def test_ray_without_retries_fails_cleanly(tiny_scene, tmp_path, local_ray):
    job = load_job_file(write_job(tiny_scene, tmp_path / "rain.####.exr", tmp_path / "job.toml"))
    local_ray.unlink(missing_ok=True)  # arm the fault again
    with pytest.raises(ray.exceptions.RayTaskError, match="injected failure"):
        render_with_ray(job, [1, 2], chunk_size=2, max_retries=0, progress=False)


def test_the_driver_side_creates_no_gl_context():
    # Importing the CLI and the backends must not load moderngl (GL lives in the workers only).
    code = (
        "import sys, compositor.cli, compositor.farm.ray_backend, compositor.farm.runner, "
        "compositor.farm.local_backend, compositor.farm.scaling; "
        "assert 'moderngl' not in sys.modules, 'moderngl imported in the driver'"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, env=subprocess_env(None), check=True, timeout=60)
