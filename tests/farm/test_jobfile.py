"""Job files: `rainify job init` writes one, `rainify render` refuses unknown or mistyped keys."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compositor.cli import main
from compositor.errors import RainifyError, SettingsError
from compositor.farm.jobfile import load_job_file, write_job_file
from compositor.settings import RenderJob

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _job_text(**extra):
    lines = ['input = "plate.####.png"', 'depth = "depth.exr"', 'output = "out/rain.####.png"']
    lines += [f"{k} = {v}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"


def _run(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.err


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        ({"rain_rat": "10.0"}, "unknown key 'rain_rat' (did you mean 'rain_rate'?)"),
        ({"colour": '"red"'}, "unknown key 'colour'"),
        ({"rain_rate": '"heavy"'}, "key 'rain_rate' must be a number"),
        ({"seed": "1.5"}, "key 'seed' must be an integer"),
        ({"splashes": '"no"'}, "key 'splashes' must be true or false"),
        ({"wind": "[1.0, 2.0]"}, "key 'wind' must be three numbers"),
        ({"fov": "0.0"}, "--fov must be > 0.0"),
        ({"rain_rate": "-3.0"}, "--rain-rate must be >= 0.0"),
    ],
)
def test_bad_keys_are_one_line_errors_naming_the_file(tmp_path, capsys, extra, fragment):
    job = tmp_path / "job.toml"
    job.write_text(_job_text(**extra))
    before = sorted(os.listdir(tmp_path))
    code, err = _run(["render", str(job)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert fragment in err
    if "key" in fragment:
        assert str(job) in err
    assert sorted(os.listdir(tmp_path)) == before  # nothing written


def test_missing_required_key(tmp_path, capsys):
    job = tmp_path / "job.toml"
    job.write_text('input = "a.mp4"\noutput = "b.mp4"\n')
    code, err = _run(["render", str(job)], capsys)
    assert code == 2 and "missing required key 'depth'" in err


def test_toml_syntax_error_names_line_and_column(tmp_path, capsys):
    job = tmp_path / "job.toml"
    job.write_text('input = "a.mp4"\ndepth = = 3\n')
    code, err = _run(["render", str(job)], capsys)
    assert code == 2
    assert str(job) in err and "line 2" in err and "column" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("kind", ["missing", "folder", "binary", "table"])
def test_unusable_job_files(tmp_path, capsys, kind):
    job = tmp_path / "job.toml"
    if kind == "folder":
        job.mkdir()
    elif kind == "binary":
        job.write_bytes(b"\xff\xfe\x00garbage")
    elif kind == "table":
        job.write_text(_job_text() + "[render]\nfov = 40.0\n")
    code, err = _run(["render", str(job)], capsys)
    assert code == 2 and str(job) in err and err.count("\n") == 1


def test_bad_frame_spec_on_the_command_line(tmp_path, capsys):
    job = tmp_path / "job.toml"
    job.write_text(_job_text())
    code, err = _run(["render", str(job), "--frames", "1-x"], capsys)
    assert code == 2 and "--frames '1-x'" in err


def test_relative_paths_are_relative_to_the_job_file(tmp_path):
    shot = tmp_path / "shot"
    shot.mkdir()
    (shot / "job.toml").write_text(_job_text(env='"/abs/env.exr"', camera='"track/shot.chan"'))
    job = load_job_file(shot / "job.toml")
    assert job.input == str(shot / "plate.####.png")
    assert job.camera == str(shot / "track" / "shot.chan")
    assert job.output == str(shot / "out" / "rain.####.png")
    assert job.env == "/abs/env.exr"


def test_job_init_writes_what_the_flags_say(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "jobs").mkdir()
    code, err = _run(
        [
            "job",
            "init",
            "plate.mp4",
            "--depth",
            "depth.exr",
            "--mask",
            "mask.png",
            "--rain-rate",
            "25",
            "--wind",
            "1,0,0.5",
            "--no-splashes",
            "--seed",
            "7",
            "--output",
            "renders/rain.####.exr",
            "-o",
            "jobs/job.toml",
        ],
        capsys,
    )
    assert code == 0, err
    data = tomllib.loads((tmp_path / "jobs" / "job.toml").read_text())
    assert data["input"] == "../plate.mp4" and data["output"] == "../renders/rain.####.exr"
    assert data["rain_rate"] == 25.0 and data["wind"] == [1.0, 0.0, 0.5]
    assert data["splashes"] is False and data["seed"] == 7
    assert "env" not in data  # None is left out
    job = load_job_file(tmp_path / "jobs" / "job.toml")
    expected = RenderJob(
        input=str(tmp_path / "plate.mp4"),
        depth=str(tmp_path / "depth.exr"),
        mask=str(tmp_path / "mask.png"),
        output=str(tmp_path / "renders/rain.####.exr"),
        rain_rate=25.0,
        wind=(1.0, 0.0, 0.5),
        splashes=False,
        seed=7,
    )
    assert job == expected


def test_every_flag_round_trips_through_a_job_file(tmp_path):
    job = RenderJob(
        input=str(tmp_path / "in.mp4"),
        depth=str(tmp_path / "d.exr"),
        output=str(tmp_path / "o.mp4"),
        mask=str(tmp_path / "m.png"),
        materials=str(tmp_path / "map.toml"),
        rain="heavy",
        rain_rate=12.5,
        wind=(0.5, 0.0, -1.0),
        fov=45.0,
        pitch=10.0,
        shutter=90.0,
        frames="1-5",
        start_frame=1001,
        seed=3,
        streaks=False,
        splash_density=0.5,
        depth_scale=0.001,
        resize_depth=True,
        near=0.5,
        far=30.0,
        max_drops=1000,
        fog=False,
        defocus=True,
        codec="libx265",
        crf=20,
        transfer="rec709",
        surface_velocity=(0.0, 0.0, 1.0),
    )
    path = write_job_file(job, tmp_path / "job.toml")
    assert load_job_file(path) == job
    assert load_job_file(path).pixel_hash() == job.pixel_hash()


def test_job_init_refuses_to_overwrite_an_input(tmp_path, capsys):
    plate = tmp_path / "plate.mp4"
    plate.write_bytes(b"not really a video")
    code, err = _run(
        ["job", "init", str(plate), "--depth", "d.exr", "--output", "o.mp4", "-o", str(plate)], capsys
    )
    assert code == 2 and "overwrite" in err
    assert plate.read_bytes() == b"not really a video"
    with pytest.raises(SettingsError):
        write_job_file(RenderJob(input="a", depth=str(tmp_path / "j.toml"), output="o"), tmp_path / "j.toml")


def test_job_init_keeps_main_command_validation(tmp_path, capsys):
    code, err = _run(
        [
            "job",
            "init",
            "a.mp4",
            "--depth",
            "d.exr",
            "--output",
            "o.mp4",
            "--rain-rate",
            "-1",
            "-o",
            str(tmp_path / "job.toml"),
        ],
        capsys,
    )
    assert code == 2 and "--rain-rate" in err
    assert not (tmp_path / "job.toml").exists()


def test_cli_as_a_user_runs_it(tmp_path):
    job = tmp_path / "job.toml"
    job.write_text(_job_text(rain_rat="3.0"))
    proc = subprocess.run(
        [sys.executable, "-m", "compositor", "render", str(job)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"rainify: error: {job}: unknown key 'rain_rat' (did you mean 'rain_rate'?)"


_KEYS = [f.name for f in dataclasses.fields(RenderJob)] + ["no_splashes", "rain-rate", "bogus"]
_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=False),
    st.text(max_size=12),
    st.lists(st.floats(-100, 100), max_size=4),
    st.lists(st.text(max_size=3), max_size=3),
)


@given(st.dictionaries(st.sampled_from(_KEYS), _VALUES, max_size=8))
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_arbitrary_job_files_give_a_job_or_a_clean_error(tmp_path, data):
    import tomli_w

    data = {k: v for k, v in data.items() if v is not None}  # TOML has no null
    data.setdefault("input", "in.mp4")
    data.setdefault("depth", "d.exr")
    data.setdefault("output", "o.####.exr")
    path = tmp_path / "job.toml"
    path.write_text(tomli_w.dumps(data))
    try:
        job = load_job_file(path)
    except RainifyError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(job, RenderJob)
