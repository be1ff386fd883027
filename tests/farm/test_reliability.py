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
