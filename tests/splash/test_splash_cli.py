"""`rainify materials ...` and `rainify splash sample`: outputs, errors, the 306 / 1.716 check."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from compositor.cli import main
from compositor.splash import SURFACE_KEYS, SplashMaterial, load_material


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_materials_list(capsys):
    code, out, _ = run(capsys, "materials", "list")
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0].split()[:3] == ["name", "category", "provenance"]
    names = {line.split()[0] for line in lines[1:]}
    assert {"wood", "brick", "umbrella_cloth", "asphalt", "grass"} <= names
    assert len(names) >= 22


def test_materials_show_toml_and_json(capsys):
    code, out, _ = run(capsys, "materials", "show", "wood")
    assert code == 0
    assert SplashMaterial.from_toml(out) == load_material("wood")
    code, out, _ = run(capsys, "materials", "show", "wood", "--format", "json")
    d = json.loads(out)
    assert set(SURFACE_KEYS) <= set(d["coefficients"])
    assert d["head_on"]["mu_N"] == 17.02


def test_materials_blend_writes_eq2(capsys, tmp_path):
    out_path = tmp_path / "new.toml"
    code, _, _ = run(capsys, "materials", "blend", "wood", "plastic", "--beta", "0.3", "-o", str(out_path))
    assert code == 0
    m = SplashMaterial.load(out_path)
    w, p = load_material("wood"), load_material("plastic")
    for key in SURFACE_KEYS:
        np.testing.assert_allclose(m.coefficients[key], 0.7 * w.coefficients[key] + 0.3 * p.coefficients[key])
    assert m.name == "new"


def test_materials_edit(capsys, tmp_path):
    out_path = tmp_path / "bouncy.toml"
    code, _, _ = run(
        capsys,
        "materials",
        "edit",
        "wood",
        "--bias",
        "mu_theta=10",
        "--bias",
        "mu_v=-50",
        "--azimuthal-scale",
        "1.5",
        "-o",
        str(out_path),
    )
    assert code == 0
    m = SplashMaterial.load(out_path)
    w = load_material("wood")
    assert m.evaluate("mu_theta", 0.0, 0.0) == pytest.approx(w.evaluate("mu_theta", 0.0, 0.0) + 10)
    assert m.evaluate("mu_v", 0.0, 0.0) == pytest.approx(w.evaluate("mu_v", 0.0, 0.0) - 50)


def test_output_never_overwrites_an_input(capsys, tmp_path):
    src = load_material("wood").save(tmp_path / "mine.toml")
    before = src.read_bytes()
    code, _, err = run(capsys, "materials", "blend", str(src), "plastic", "--beta", "0.5", "-o", str(src))
    assert code == 2
    assert "overwrite an input" in err and str(src) in err
    assert src.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.toml"]  # no temp files left


def test_user_errors_are_one_line(capsys, tmp_path):
    code, out, err = run(capsys, "materials", "show", "woood")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "did you mean 'wood'" in err
    code, _, err = run(
        capsys, "materials", "edit", "wood", "--bias", "mu_theta", "-o", str(tmp_path / "x.toml")
    )
    assert code == 2 and "KEY=VALUE" in err
    assert not (tmp_path / "x.toml").exists()
    code, _, err = run(capsys, "splash", "sample", "--material", "wood", "--alpha", "-3")
    assert code == 2 and "--alpha" in err


def read_csv(text):
    header = text.split("\n", 1)[0].split(",")
    data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
    return {k: data[:, i] for i, k in enumerate(header)}


def test_splash_sample_reference_wood(capsys):
    """`rainify splash sample --material wood --alpha 0 --events 2000`: 306 +- 5 %, 1.716 +- 2 %."""
    code, out, _ = run(capsys, "splash", "sample", "--material", "wood", "--alpha", "0", "--events", "2000")
    assert code == 0
    cols = read_csv(out)
    for c in (
        "event",
        "droplet",
        "phi_deg",
        "theta_deg",
        "speed_m_s",
        "vx_local",
        "vy_local",
        "vz_local",
        "radius_m",
    ):
        assert c in cols
    per_splash = cols["event"].size / 2000
    assert per_splash == pytest.approx(306.36, rel=0.05)
    assert cols["speed_m_s"].mean() == pytest.approx(1.716, rel=0.02)
    v = np.stack([cols["vx_local"], cols["vy_local"], cols["vz_local"]], axis=1)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), cols["speed_m_s"], rtol=1e-6)


def test_splash_sample_json_to_file_with_drop_options(capsys, tmp_path):
    out_path = tmp_path / "s.json"
    code, _, _ = run(
        capsys,
        "splash",
        "sample",
        "--material",
        "plastic",
        "--alpha",
        "30",
        "--events",
        "5",
        "--seed",
        "3",
        "--impact-speed",
        "4.0",
        "--drop-radius-mm",
        "2",
        "--format",
        "json",
        "-o",
        str(out_path),
    )
    assert code == 0
    d = json.loads(out_path.read_text())
    assert d["n_events"] == 5 and d["drop_radius_m"] == pytest.approx(2e-3)
    assert d["droplets"] and {"event", "phi_deg", "speed_m_s"} <= set(d["droplets"][0])


def test_output_never_overwrites_a_shipped_preset(capsys):
    from compositor._resources import presets_dir

    preset = presets_dir("materials") / "wood.toml"
    before = preset.read_bytes()
    code, _, err = run(capsys, "materials", "edit", "wood", "--bias", "mu_N=1", "-o", str(preset))
    assert code == 2 and "overwrite an input" in err
    assert preset.read_bytes() == before
