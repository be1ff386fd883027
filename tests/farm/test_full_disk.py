"""A full disk while writing a sequence: one line, exit 2, and no partial file under a final name.

The render runs in a private mount namespace on a small tmpfs (``unshare -rm``: an
unprivileged user namespace, so no root is needed), which fills up a few frames into the
shot. OpenImageIO's PNG writer reports success on a full disk, so without rainify's own
checked copy (compositor._atomic) a truncated frame was renamed into place and the manifest
write then failed with a traceback.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

from compositor.farm.manifest import FrameManifest

from .conftest import REPO, frame_files, subprocess_env, temp_files, write_job

#: tmpfs size: a 64x36 noise PNG frame of the tiny shot takes 2 pages of 4 KiB, its manifest
#: record 1 more, so the disk fills after a handful of the 24 frames.
TMPFS_SIZE = "40k"


def _unshare_works(folder) -> bool:
    if shutil.which("unshare") is None or not sys.platform.startswith("linux"):
        return False
    probe = subprocess.run(
        ["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size=16k tmpfs {folder}"],
        capture_output=True,
    )
    return probe.returncode == 0


def _readable_image(path) -> bool:
    buf = oiio.ImageBuf(str(path))
    pixels = buf.get_pixels(oiio.UINT8)
    return not buf.has_error and pixels is not None and pixels.shape[:2] == (36, 64)


def test_full_disk_while_writing_a_png_sequence(tiny_scene, cache_dir, tmp_path):
    disk, snapshot = tmp_path / "disk", tmp_path / "snapshot"
    disk.mkdir()
    snapshot.mkdir()
    if not _unshare_works(disk):
        pytest.skip("unprivileged mount namespaces (unshare -rm) are not available here")
    job = write_job(tiny_scene, disk / "rain.####.png", tmp_path / "job.toml")
    render = f"{sys.executable} -m compositor render {job} --frames 1-24"
    script = (
        f"mount -t tmpfs -o size={TMPFS_SIZE} tmpfs {disk} || exit 99; "
        f"{render}; rc=$?; cp -a {disk}/. {snapshot}/; exit $rc"
    )
    proc = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script],
        cwd=REPO,
        env=subprocess_env(cache_dir),
        capture_output=True,
        text=True,
        timeout=600,
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(lines) == 1 and lines[0].startswith("rainify: error: "), proc.stderr
    assert lines[0].endswith("cannot write (No space left on device)"), lines[0]
    frames = frame_files(snapshot)
    assert 0 < len(frames) < 24, frames  # the disk filled mid-shot
    for name in frames:  # every file under a final name is whole
        assert _readable_image(snapshot / name), f"{name} is partial"
    assert temp_files(snapshot) == []
    done = FrameManifest(snapshot / "rain.####.png").done_frames(_hash(job))
    assert set(done) <= {int(n.split(".")[1]) for n in frames}


def test_an_injected_enospc_leaves_the_old_file(tmp_path, monkeypatch):
    """Where no tmpfs can be mounted: ENOSPC from the kernel half-way through a write."""
    import errno

    from compositor import _atomic
    from compositor.errors import InputError
    from compositor.io import write_image

    target = tmp_path / "f.0001.png"
    old = np.full((36, 64, 3), 7, np.uint8)
    write_image(target, old)
    before = target.read_bytes()
    real_write = os.write

    def full_disk(fd, data):
        real_write(fd, bytes(memoryview(data)[: len(data) // 2]))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(_atomic.os, "write", full_disk)
    with pytest.raises(InputError, match=r"f\.0001\.png: cannot write \(No space left on device\)"):
        write_image(target, np.zeros((36, 64, 3), np.uint8))
    with pytest.raises(InputError, match=r"cannot write \(No space left on device\)"):
        _atomic.atomic_write_text(tmp_path / "record.json", "{}")
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["f.0001.png"]


def _hash(job_path) -> str:
    from compositor.farm.jobfile import load_job_file

    return load_job_file(job_path).pixel_hash()
