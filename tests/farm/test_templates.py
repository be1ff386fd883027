"""Farm-manager templates: the docs show them, and the command each produces renders its chunk."""

from __future__ import annotations

import re

import pytest

from compositor.farm.templates import COMMAND_TEMPLATES, MANAGERS, expand_command, tractor_job_script

from .conftest import REPO, assert_same_frames, cli, frame_files, write_job

DOC = (REPO / "docs" / "farm.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("manager", MANAGERS)
def test_docs_show_every_template(manager):
    assert f"\n{COMMAND_TEMPLATES[manager]}\n" in DOC


def test_docs_show_each_managers_own_job_format():
    assert "--frames #FRAMESPEC#" in DOC  # OpenCue layer command
    assert "Arguments=render /mnt/shows/shot010/shot010.toml --frames <STARTFRAME>-<ENDFRAME>" in DOC
    assert "RemoteCmd {rainify render /mnt/shows/shot010/shot010.toml --frames 1001-1010}" in DOC
    assert 'args: ["render", settings.job_file, "--frames", chunk]' in DOC


def test_docs_tractor_example_is_what_the_generator_writes():
    script = tractor_job_script(
        "/mnt/shows/shot010/shot010.toml", range(1001, 1021), 10, title="shot010 rain"
    )
    assert script.strip() in DOC


def test_expansion_follows_each_managers_tokens():
    assert expand_command("opencue", "/s/job.toml", [71, 72]) == [
        "rainify",
        "render",
        "/s/job.toml",
        "--frames",
        "71-72",
    ]
    assert expand_command("opencue", "/s/job.toml", [1, 3, 5])[-1] == "1-5x2"
    assert expand_command("deadline", "/s/a b.toml", [10, 11, 12]) == [
        "rainify",
        "render",
        "/s/a b.toml",
        "--frames",
        "10-12",
    ]
    with pytest.raises(ValueError):
        expand_command("deadline", "/s/job.toml", [1, 3])  # only first and last reach the command
    with pytest.raises(ValueError):
        expand_command("slurm", "/s/job.toml", [1])


def test_four_managers_render_four_chunks_of_one_shot(tiny_scene, reference, tmp_path, capsys):
    # One shot, as a farm would split it: each manager's task renders one chunk.
    job = str(write_job(tiny_scene, tmp_path / "out" / "rain.####.exr", tmp_path / "shot" / "job.toml"))
    chunks = {"opencue": [1, 2], "deadline": [3], "tractor": [4], "flamenco": [5]}
    script = tractor_job_script(job, chunks["tractor"], 1)
    tractor_cmd = re.search(r"RemoteCmd \{(.*)\} -service", script).group(1)
    for manager, frames in chunks.items():
        argv = expand_command(manager, job, frames)
        if manager == "tractor":
            assert " ".join(argv) == tractor_cmd
        assert argv[0] == "rainify"
        code, err = cli(capsys, *argv[1:])  # the `rainify` entry point, in this process
        assert code == 0 and f"wrote {len(frames)} frame(s)" in err, (manager, err)
    assert frame_files(tmp_path / "out") == [f"rain.{k:04d}.exr" for k in range(1, 6)]
    assert_same_frames(tmp_path / "out", reference["beauty"], range(1, 6))
