"""``rainify measure``, ``rainify fit``, ``rainify rig``: happy paths and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from compositor.cli import main
from compositor.splash import SURFACE_KEYS, load_material
from compositor.splash.rig import LightSheetRig, write_frames


def run(argv, capsys):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return code, err


def one_line_error(code, err, *needles):
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("rainify: error:"), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def rows_csv(tmp_path_factory):
    out = tmp_path_factory.mktemp("rows") / "rows.csv"
    assert (
        main(["rig", "sample-rows", "--material", "plastic", "--events", "10", "--seed", "3", "-o", str(out)])
        == 0
    )
    return out


# ---------------------------------------------------------------------- happy paths
def test_sample_rows_then_fit_with_report(rows_csv, tmp_path, capsys):
    out, report = tmp_path / "plastic_fit.toml", tmp_path / "fit.png"
    code, err = run(["fit", rows_csv, "-o", out, "--category", "smooth", "--report", report], capsys)
    assert code == 0, err
    mat = load_material(out)
    assert mat.name == "plastic_fit" and set(mat.fit_rms_percent) == set(SURFACE_KEYS)
    assert report.stat().st_size > 10_000 and report.read_bytes()[:4] == b"\x89PNG"
    assert "RMS" in err
    # Plastic head-on: 2.57 droplets per sector (EGSR07 Fig. 12); 10 splashes get close.
    assert mat.head_on()["mu_N"] == pytest.approx(2.57, rel=0.25)


def test_simulate_then_measure(tmp_path, capsys):
    video = tmp_path / "ls.mp4"
    code, err = run(
        ["rig", "simulate", "--material", "plastic", "--alpha", "10", "--events", "2", "-o", video], capsys
    )
    assert code == 0, err
    rig = tmp_path / "ls.rig.toml"
    assert video.is_file() and rig.is_file()
    rows = tmp_path / "m.csv"
    code, err = run(["measure", video, "--rig", rig, "--alpha", "10", "-o", rows], capsys)
    assert code == 0, err
    header = rows.read_text().splitlines()[0].split(",")
    assert header[:5] == ["event", "alpha_deg", "phi_deg", "theta_deg", "speed_m_s"]
    assert "2 impact(s)" in err and "split" in err


# ---------------------------------------------------------------------- bad input
def test_video_without_impact(tmp_path, capsys):
    rng = np.random.default_rng(0)
    frames = np.clip(12 + 2 * rng.standard_normal((8, 480, 640)), 0, 255).astype(np.uint8)
    frames[5, 100:103, 200:203] = 200  # one droplet-sized dot, no impact flash
    video = tmp_path / "dark.mp4"
    write_frames(frames, video, 60.0)
    rig = LightSheetRig().save(tmp_path / "rig.toml")
    out = tmp_path / "rows.csv"
    code, err = run(["measure", video, "--rig", rig, "--alpha", "0", "-o", out], capsys)
    one_line_error(code, err, "dark.mp4", "no detectable impact")
    assert not out.exists()


def test_rig_with_missing_fields(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text('focal_px = 400.0\nfps = 60.0\nwidth = 640\nheight = 480\nsheet_side = "+y"\n')
    video = tmp_path / "v.mp4"
    write_frames(np.zeros((2, 480, 640), np.uint8), video, 60.0)
    out = tmp_path / "rows.csv"
    code, err = run(["measure", video, "--rig", rig, "--alpha", "0", "-o", out], capsys)
    one_line_error(code, err, "rig.toml", "sheet_distance_m", "sheet_depth_m")
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ("", ("is empty",)),
        ("\n\n", ("is empty",)),
        ("event,alpha_deg,phi_deg\n0,0,10\n", ("missing column", "theta_deg", "speed_m_s")),
        ("event,alpha_deg,phi_deg,theta_deg,speed_m_s\n", ("no droplet rows",)),
        (
            "event,alpha_deg,phi_deg,theta_deg,speed_m_s\n0,0,10,40,1.5\n0,0,abc,40,1.5\n",
            ("row 3", "phi_deg", "abc"),
        ),
        ("event,alpha_deg,phi_deg,theta_deg,speed_m_s\n0,95,10,40,1.5\n", ("row 2", "alpha_deg", "0-90")),
        ("event,alpha_deg,phi_deg,theta_deg,speed_m_s\n0,-5,10,40,1.5\n", ("row 2", "alpha_deg")),
        ("event,alpha_deg,phi_deg,theta_deg,speed_m_s\n0,10,10,40,-1\n", ("row 2", "speed_m_s")),
    ],
)
def test_bad_rows_csv(tmp_path, capsys, text, needles):
    src = tmp_path / "bad.csv"
    src.write_text(text)
    out, report = tmp_path / "m.toml", tmp_path / "r.png"
    code, err = run(["fit", src, "-o", out, "--report", report], capsys)
    one_line_error(code, err, "bad.csv", *needles)
    assert not out.exists() and not report.exists()
    assert src.read_text() == text


def test_alphas_progression(tmp_path, capsys):
    out = tmp_path / "rows.csv"
    code, err = run(
        [
            "rig",
            "sample-rows",
            "--material",
            "plastic",
            "--alphas",
            "0,25,...,50",
            "--events",
            "2",
            "-o",
            out,
        ],
        capsys,
    )
    assert code == 0, err
    from compositor.splash.fit import read_rows_csv

    assert read_rows_csv(out).alphas_deg().tolist() == [0.0, 25.0, 50.0]


def test_inclinations_outside_range(tmp_path, capsys, rows_csv):
    out = tmp_path / "rows.csv"
    code, err = run(["rig", "sample-rows", "--material", "wood", "--alphas", "0,100", "-o", out], capsys)
    one_line_error(code, err, "100", "0-90")
    code, err = run(
        ["rig", "simulate", "--material", "wood", "--alpha", "91", "-o", tmp_path / "v.mp4"], capsys
    )
    one_line_error(code, err, "--alpha")
    code, err = run(["measure", rows_csv, "--rig", "x.toml", "--alpha", "-1", "-o", out], capsys)
    one_line_error(code, err, "--alpha")
    assert not out.exists() and not (tmp_path / "v.mp4").exists()


def test_fit_never_overwrites_its_input(rows_csv, capsys):
    before = rows_csv.read_bytes()
    code, err = run(["fit", rows_csv, "-o", rows_csv], capsys)
    one_line_error(code, err, "overwrite")
    assert rows_csv.read_bytes() == before
