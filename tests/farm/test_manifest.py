"""The per-frame manifest: done for the same settings and intact files only; atomic; multi-process."""

from __future__ import annotations

import json
import multiprocessing
import os

from compositor.farm.manifest import MANIFEST_DIRNAME, FrameManifest


def _write(path, payload=b"frame"):
    with open(path, "wb") as fh:
        fh.write(payload)
    return str(path)


def test_done_only_for_the_same_settings(tmp_path):
    pattern = str(tmp_path / "out.####.exr")
    frame = _write(tmp_path / "out.0001.exr")
    manifest = FrameManifest(pattern)
    assert not manifest.is_done(1, "h1", [frame])
    manifest.mark_done(1, "h1", [frame])
    assert manifest.is_done(1, "h1", [frame])
    assert not manifest.is_done(1, "h2", [frame])  # a changed setting re-renders
    assert not manifest.is_done(2, "h1", [frame])  # another frame
    assert manifest.done_frames("h1") == [1]
    assert manifest.done_frames("h2") == []


def test_records_live_in_a_hidden_folder_beside_the_sequence(tmp_path):
    frame = _write(tmp_path / "a.0003.png")
    manifest = FrameManifest(tmp_path / "a.####.png")
    manifest.mark_done(3, "h", [frame])
    assert os.path.dirname(os.path.dirname(manifest.record_path(3))) == str(tmp_path / MANIFEST_DIRNAME)
    # only the record, no temporary file, is left
    assert os.listdir(manifest.directory) == [os.path.basename(manifest.record_path(3))]
    record = json.loads(open(manifest.record_path(3)).read())
    assert record["frame"] == 3 and record["settings_hash"] == "h"
    assert record["files"][0]["path"] == "a.0003.png"  # relative: the shot folder may move


def test_two_patterns_in_one_folder_do_not_mix(tmp_path):
    beauty = _write(tmp_path / "beauty.0001.exr")
    aov = _write(tmp_path / "aov.0001.exr")
    m_beauty = FrameManifest(tmp_path / "beauty.####.exr")
    m_aov = FrameManifest(tmp_path / "aov.####.exr")
    m_beauty.mark_done(1, "h", [beauty])
    assert not m_aov.is_done(1, "h", [aov])
    assert m_beauty.directory != m_aov.directory


def test_a_changed_deleted_or_unexpected_file_is_not_done(tmp_path):
    frame = _write(tmp_path / "out.0001.exr", b"12345")
    manifest = FrameManifest(tmp_path / "out.####.exr")
    manifest.mark_done(1, "h", [frame])
    # truncated (size differs)
    _write(frame, b"12")
    assert not manifest.is_done(1, "h", [frame])
    manifest.mark_done(1, "h", [frame])
    assert manifest.is_done(1, "h", [frame])
    # replaced with the same size but a new modification time
    st = os.stat(frame)
    os.utime(frame, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))
    assert not manifest.is_done(1, "h", [frame])
    manifest.mark_done(1, "h", [frame])
    # an expected file (an AOV) the record does not name
    extra = _write(tmp_path / "out_aov.0001.exr")
    assert not manifest.is_done(1, "h", [frame, extra])
    assert not manifest.is_done(1, "h", [])
    os.remove(frame)
    assert not manifest.is_done(1, "h", [frame])


def test_corrupt_or_foreign_record_is_not_done(tmp_path):
    frame = _write(tmp_path / "out.0001.exr")
    manifest = FrameManifest(tmp_path / "out.####.exr")
    manifest.mark_done(1, "h", [frame])
    with open(manifest.record_path(1), "w") as fh:
        fh.write('{"frame": 1, "settings_hash": "h", "fil')  # half a record
    assert not manifest.is_done(1, "h", [frame])
    with open(manifest.record_path(1), "w") as fh:
        json.dump([1, 2], fh)
    assert not manifest.is_done(1, "h", [frame])
    manifest.forget(1)
    manifest.forget(1)  # twice is fine
    assert not os.path.exists(manifest.record_path(1))


def test_mark_done_refuses_missing_files(tmp_path):
    manifest = FrameManifest(tmp_path / "out.####.exr")
    try:
        manifest.mark_done(1, "h", [tmp_path / "out.0001.exr"])
    except FileNotFoundError:
        pass
    else:  # pragma: no cover
        raise AssertionError("marking a missing file done must fail")
    assert not os.path.exists(manifest.record_path(1))


def test_negative_frames(tmp_path):
    frame = _write(tmp_path / "out.-0002.exr")
    manifest = FrameManifest(tmp_path / "out.####.exr")
    manifest.mark_done(-2, "h", [frame])
    assert manifest.is_done(-2, "h", [frame])
    assert not manifest.is_done(2, "h", [frame])
    assert manifest.done_frames("h") == [-2]


def _mark_range(folder, frames):
    manifest = FrameManifest(os.path.join(folder, "out.####.exr"))
    for k in frames:
        path = os.path.join(folder, f"out.{k:04d}.exr")
        with open(path, "wb") as fh:
            fh.write(b"x" * k)
        manifest.mark_done(k, "h", [path])


def test_processes_mark_frames_concurrently(tmp_path):
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_mark_range, args=(str(tmp_path), range(s, 41, 2))) for s in (1, 2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    manifest = FrameManifest(tmp_path / "out.####.exr")
    assert manifest.done_frames("h") == list(range(1, 41))
    assert all(manifest.is_done(k, "h", [tmp_path / f"out.{k:04d}.exr"]) for k in range(1, 41))
    assert not [n for n in os.listdir(manifest.directory) if n.startswith(".tmp-")]
