"""Ctrl-C and SIGKILL: finished frames kept, nothing half-written left, a re-run resumes.

A ``sitecustomize`` module put on the PYTHONPATH of the render process (and so of its spawned
workers) makes the interruption deterministic: it holds frame 3 in the renderer (so the
test's SIGINT arrives mid-frame), or SIGKILLs the process at a chosen point of writing
frame 3, the worst moments for a sequence on disk.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from compositor.farm.manifest import FrameManifest

from .conftest import REPO, assert_same_frames, cli, frame_files, subprocess_env, temp_files, write_job

SITECUSTOMIZE = """
import os, signal, time
_hang = os.environ.get("RAINIFY_TEST_HANG_FRAME")
_kill = os.environ.get("RAINIFY_TEST_KILL")
if _hang or _kill:
    import compositor.pipeline as _pipeline
    from compositor.farm import manifest as _manifest
if _hang:
    _render = _pipeline.FrameRenderer.render
    def render(self, frame_number, background, *inputs, **options):
        if frame_number == int(_hang):
            with open(os.environ["RAINIFY_TEST_READY"], "w") as fh:
                fh.write(str(os.getpid()))
            time.sleep(120)  # a very long frame; SIGINT interrupts it
        return _render(self, frame_number, background, *inputs, **options)
    _pipeline.FrameRenderer.render = render
if _kill:
    _where, _frame = _kill.split(":")
    _tag = "rain.%04d.exr" % int(_frame)
    if _where == "before-rename":  # the frame's temporary file is written, not yet renamed
        _replace = os.replace
        def replace(src, dst, *a, **k):
            if os.fspath(dst).endswith(_tag):
                os.kill(os.getpid(), signal.SIGKILL)
            return _replace(src, dst, *a, **k)
        os.replace = replace
    elif _where == "before-record":  # renamed into place, manifest record not yet written
        _mark = _manifest.FrameManifest.mark_done
        def mark_done(self, frame_number, settings_hash, paths):
            if frame_number == int(_frame):
                os.kill(os.getpid(), signal.SIGKILL)
            return _mark(self, frame_number, settings_hash, paths)
        _manifest.FrameManifest.mark_done = mark_done
"""


@pytest.fixture
def hooks(tmp_path):
    folder = tmp_path / "hooks"
    folder.mkdir()
    (folder / "sitecustomize.py").write_text(SITECUSTOMIZE)
    return folder


def _start(job, hooks, cache, *args, **env):
    # faulthandler: a render that does not stop is made to print every thread's stack
    # (SIGABRT, _wait_for_exit), so that a hang says where it hangs
    environment = subprocess_env(cache, PYTHONFAULTHANDLER="1", **env)
    environment["PYTHONPATH"] = os.pathsep.join([str(hooks), environment["PYTHONPATH"]])
    return subprocess.Popen(
        [sys.executable, "-m", "compositor", "render", str(job), "--frames", "1-4", *args],
        cwd=REPO,
        env=environment,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # the render as a terminal starts it: under `nohup` the tests' own SIGHUP is ignored, and
        # rainify rightly leaves an ignored SIGHUP alone, so the child would never see the signal
        preexec_fn=_default_sighup,
    )


def _default_sighup() -> None:
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _wait_for_exit(proc, timeout_s: float = 30.0) -> None:
    """Wait for the render to end; if it does not, fail with the stacks of its threads."""
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        raise AssertionError(
            f"the render did not stop within {timeout_s:g} s; its threads:\n{proc.stderr.read()[-12000:]}"
        ) from None


def _wait_for(paths, proc, timeout_s=300.0):
    deadline = time.monotonic() + timeout_s
    while not all(os.path.exists(p) for p in paths):
        if proc.poll() is not None:
            raise AssertionError(f"render ended ({proc.returncode}) before frame 3:\n{proc.stderr.read()}")
        assert time.monotonic() < deadline, "render never reached frame 3"
        time.sleep(0.02)


def _interrupt(proc) -> float:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _wait_for_exit(proc)
    return time.monotonic() - t0


@pytest.mark.parametrize("workers", [1, 2])
def test_sigint_keeps_finished_frames_and_a_rerun_resumes(
    tiny_scene, reference, cache_dir, tmp_path, hooks, capsys, workers
):
    out = tmp_path / "out"
    job = write_job(tiny_scene, out / "rain.####.exr", tmp_path / "job.toml")
    ready = tmp_path / "ready"
    # with two workers, frames 1-2 and 3-4 are rendered side by side; frame 3 hangs
    args = ["--workers", "2", "--chunk", "2"] if workers == 2 else []
    proc = _start(job, hooks, cache_dir, *args, RAINIFY_TEST_HANG_FRAME="3", RAINIFY_TEST_READY=str(ready))
    _wait_for([ready, out / "rain.0001.exr", out / "rain.0002.exr"], proc)
    stop_s = _interrupt(proc)
    stderr = proc.stderr.read()
    assert proc.returncode == 130, stderr
    assert "rainify: interrupted" in stderr and "Traceback" not in stderr
    assert stop_s < 10.0, f"took {stop_s:.1f} s to stop"  # the promise is 1-2 s; 10 s is a hang guard
    assert frame_files(out) == ["rain.0001.exr", "rain.0002.exr"]
    assert temp_files(out) == []
    assert FrameManifest(out / "rain.####.exr").done_frames(_hash(job)) == [1, 2]
    assert_same_frames(out, reference["beauty"], [1, 2])
    code, err = cli(capsys, "render", job, "--frames", "1-4")
    assert code == 0 and "wrote 2 frame(s)" in err and "(2 already done, skipped)" in err
    assert_same_frames(out, reference["beauty"], range(1, 5))
    assert temp_files(out) == []


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_removes_a_half_written_video(tiny_scene, cache_dir, tmp_path, hooks, capsys, signum):
    """SIGTERM (farm managers, `timeout`) and SIGHUP (a closed terminal) act as Ctrl-C does."""
    video = tmp_path / "out" / "rain.mp4"
    job = write_job(tiny_scene, video, tmp_path / "job.toml")
    ready = tmp_path / "ready"
    proc = _start(job, hooks, cache_dir, RAINIFY_TEST_HANG_FRAME="3", RAINIFY_TEST_READY=str(ready))
    _wait_for([ready], proc)
    proc.send_signal(signum)
    _wait_for_exit(proc)
    stderr = proc.stderr.read()
    assert proc.returncode == 128 + signum, stderr  # the shell's status for a signal
    assert "rainify: interrupted" in stderr and "Traceback" not in stderr
    folder = video.parent
    assert not folder.exists() or os.listdir(folder) == []
    code, err = cli(capsys, "render", job, "--frames", "1-4")
    assert code == 0 and "wrote 4 frame(s)" in err and video.stat().st_size > 0


@pytest.mark.parametrize("where", ["before-rename", "before-record"])
def test_sigkill_mid_frame_then_rerun_equals_an_uninterrupted_run(
    tiny_scene, reference, cache_dir, tmp_path, hooks, capsys, where
):
    out = tmp_path / "out"
    job = write_job(tiny_scene, out / "rain.####.exr", tmp_path / "job.toml")
    proc = _start(job, hooks, cache_dir, RAINIFY_TEST_KILL=f"{where}:3")
    proc.wait(timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()
    manifest = FrameManifest(out / "rain.####.exr")
    assert manifest.done_frames(_hash(job)) == [1, 2]
    if where == "before-record":
        assert frame_files(out) == ["rain.0001.exr", "rain.0002.exr", "rain.0003.exr"]  # not recorded
    else:
        assert frame_files(out) == ["rain.0001.exr", "rain.0002.exr"] and temp_files(out)  # a temporary
    assert_same_frames(out, reference["beauty"], [1, 2])
    code, err = cli(capsys, "render", job, "--frames", "1-4")
    assert code == 0 and "wrote 2 frame(s)" in err and "(2 already done, skipped)" in err
    assert frame_files(out) == [f"rain.{k:04d}.exr" for k in range(1, 5)]
    assert_same_frames(out, reference["beauty"], range(1, 5))
    assert manifest.done_frames(_hash(job)) == [1, 2, 3, 4]


def test_sigkill_of_the_driver_takes_its_workers_along(tiny_scene, cache_dir, tmp_path, hooks):
    """kill -9 of `rainify render --workers 2`: every worker (one busy with a frame, one idle
    on its task pipe) and multiprocessing's helper are gone within 5 s."""
    import psutil

    out = tmp_path / "out"
    job = write_job(tiny_scene, out / "rain.####.exr", tmp_path / "job.toml")
    ready = tmp_path / "ready"
    proc = _start(
        job,
        hooks,
        cache_dir,
        "--workers",
        "2",
        "--chunk",
        "2",
        RAINIFY_TEST_HANG_FRAME="3",
        RAINIFY_TEST_READY=str(ready),
    )
    _wait_for([ready, out / "rain.0001.exr", out / "rain.0002.exr"], proc)
    children = psutil.Process(proc.pid).children(recursive=True)
    assert len(children) >= 2, children
    proc.kill()
    proc.wait(timeout=30)
    gone, alive = psutil.wait_procs(children, timeout=5.0)
    for p in alive:  # do not leave them behind for the next test, whatever happens
        p.kill()
    assert not alive, f"{len(alive)} of {len(children)} child processes outlived the killed driver by 5 s"


def _hash(job_path) -> str:
    from compositor.farm.jobfile import load_job_file

    return load_job_file(job_path).pixel_hash()
