"""The material model: evaluation conventions, TOML round trip, validation, preset lookup."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compositor.errors import InputError
from compositor.splash import SURFACE_KEYS, SplashMaterial, list_materials, load_material
from compositor.splash.model import SIGMA_FLOOR, fold_phi_deg


def _toml_with(material: SplashMaterial, key: str, values) -> str:
    d = material.to_dict()
    d["coefficients"][key] = values
    import tomli_w

    return tomli_w.dumps(d)


def test_fold_phi_mirrors_and_wraps():
    phi = np.array([-180.0, -170.0, -10.0, 0.0, 10.0, 190.0, 350.0, 540.0])
    np.testing.assert_allclose(fold_phi_deg(phi), [180, 170, 10, 0, 10, 170, 10, 180])


def test_mirror_symmetry_of_every_surface(dense_material):
    a = np.linspace(0, 50, 11)[:, None]
    p = np.linspace(0, 180, 19)[None, :]
    for key in SURFACE_KEYS:
        np.testing.assert_array_equal(dense_material.evaluate(key, a, -p), dense_material.evaluate(key, a, p))
        np.testing.assert_allclose(
            dense_material.evaluate(key, a, p + 360.0),
            dense_material.evaluate(key, a, p),
            rtol=1e-12,
        )


def test_alpha_is_clipped_to_the_measured_range(dense_material):
    for key in SURFACE_KEYS:
        assert dense_material.evaluate(key, 70.0, 30.0) == dense_material.evaluate(key, 50.0, 30.0)
        assert dense_material.evaluate(key, -5.0, 30.0) == dense_material.evaluate(key, 0.0, 30.0)


def test_evaluate_matches_the_polynomial_in_paper_order(wood):
    a, p = 30.0, 40.0
    terms = np.array([1, a, p, a * p, a * a, p * p, a * a * p, p * p * a, a**3, p**3])
    for key in SURFACE_KEYS:
        c = wood.coefficients[key]
        assert wood.evaluate(key, a, p) == pytest.approx(float(terms[: c.size] @ c), rel=1e-12)


def test_evaluate_many_is_evaluate_on_one_shared_grid(wood):
    # the sampler's shared-terms path: bit for bit what evaluate gives, folding, clipping and
    # the sigma floors included (alpha beyond the measured range, phi of both signs)
    a = np.linspace(-5.0, 60.0, 14)[:, None]
    p = np.linspace(-180.0, 180.0, 25)[None, :]
    many = wood.evaluate_many(SURFACE_KEYS, a, p)
    for key in SURFACE_KEYS:
        np.testing.assert_array_equal(many[key], wood.evaluate(key, a, p))
    with pytest.raises(KeyError, match="mu_X"):
        wood.evaluate_many(("mu_X",), a, p)


def test_sigma_is_clamped_to_its_floor():
    coeffs = {
        "mu_N": [5, 0, 0, 0, 0, 0],
        "sigma_N": [-1, 0, 0, 0, 0, 0],
        "mu_v": [1000] + [0] * 9,
        "sigma_v": [-5] + [0] * 9,
        "mu_theta": [30, 0, 0, 0, 0, 0],
        "sigma_theta": [-2] + [0] * 9,
        "shape_theta": [0, 0, 0, 0, 0, 0],
    }
    m = SplashMaterial("bad", "misc", coeffs, 1, 1, False, "test")
    for key, floor in SIGMA_FLOOR.items():
        assert m.evaluate(key, 10.0, 20.0) == floor
    with pytest.raises(InputError, match="sigma_N"):
        m.validate("bad.toml")


def test_head_on_is_the_azimuthal_mean_at_alpha_zero(dense_material, wood):
    h = dense_material.head_on()
    phi = np.linspace(0, 180, 200001)
    for key in SURFACE_KEYS:
        raw = dense_material.evaluate_raw(key, 0.0, phi)
        assert h[key] == pytest.approx(np.trapezoid(raw, phi) / 180.0, rel=1e-9)
    assert wood.head_on()["mu_N"] == 17.02
    assert wood.head_on()["mu_v"] == 1715.7


def test_toml_round_trip_is_exact_for_every_preset(tmp_path):
    for m in list_materials():
        again = SplashMaterial.from_toml(m.to_toml(), source="x")
        assert again == m
        for key in SURFACE_KEYS:
            assert again.coefficients[key].tobytes() == m.coefficients[key].tobytes()
        path = m.save(tmp_path / f"{m.name}.toml")
        assert SplashMaterial.load(path) == m


def test_round_trip_keeps_fit_rms(dense_material, tmp_path):
    from dataclasses import replace

    m = replace(dense_material, fit_rms_percent={"mu_N": 5.13, "sigma_N": 6.25})
    assert SplashMaterial.load(m.save(tmp_path / "d.toml")) == m


@pytest.mark.parametrize(
    ("key", "values", "expect"),
    [
        ("sigma_v", [-10.0] + [0.0] * 9, "coefficients.sigma_v: must be > 0"),
        ("mu_v", [100.0, -10.0] + [0.0] * 8, "coefficients.mu_v: must be > 0"),
        ("mu_N", [1.0, 2.0, 3.0], "coefficients.mu_N: expected 6 numbers"),
        ("sigma_theta", [10.0] * 6, "coefficients.sigma_theta: expected 10 numbers"),
        ("mu_theta", [math.nan, 0, 0, 0, 0, 0], "coefficients.mu_theta: contains a non-finite"),
        ("shape_theta", ["a", 0, 0, 0, 0, 0], "coefficients.shape_theta: must be a list of numbers"),
    ],
)
def test_validation_errors_name_file_and_field(wood, tmp_path, key, values, expect):
    path = tmp_path / "broken.toml"
    path.write_text(_toml_with(wood, key, values))
    with pytest.raises(InputError) as info:
        SplashMaterial.load(path)
    message = str(info.value)
    assert message.startswith(str(path))
    assert expect in message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda d: d.pop("crown_height_mm"), "crown_height_mm: missing"),
        (lambda d: d.update(category="squishy"), "category:"),
        (lambda d: d.update(colour="red"), "unknown field"),
        (lambda d: d["coefficients"].pop("mu_v"), "coefficients.mu_v: missing"),
        (lambda d: d.update(forms_corona="yes"), "forms_corona"),
    ],
)
def test_validation_of_other_fields(wood, tmp_path, edit, expect):
    import tomli_w

    d = wood.to_dict()
    edit(d)
    path = tmp_path / "m.toml"
    path.write_text(tomli_w.dumps(d))
    with pytest.raises(InputError, match=expect) as info:
        SplashMaterial.load(path)
    assert str(path) in str(info.value)


def test_bad_toml_syntax_and_missing_file(tmp_path):
    p = tmp_path / "syntax.toml"
    p.write_text("name = \n")
    with pytest.raises(InputError, match="not valid TOML") as info:
        load_material(p)
    assert str(p) in str(info.value)
    with pytest.raises(InputError, match="no such material file"):
        load_material(tmp_path / "absent.toml")


def test_load_material_by_name_and_nearest_suggestion():
    assert load_material("rusted iron").name == "rusted_iron"
    assert load_material("Umbrella-Cloth").name == "umbrella_cloth"
    with pytest.raises(InputError, match="did you mean 'wood'"):
        load_material("woood")


def test_material_is_immutable(wood):
    with pytest.raises(ValueError):
        wood.coefficients["mu_N"][0] = 1.0
    with pytest.raises(TypeError):
        wood.coefficients["mu_N"] = np.zeros(6)


def test_flat_layout_with_top_level_surfaces_is_accepted(wood, tmp_path):
    import tomli_w

    d = wood.to_dict()
    d.update(d.pop("coefficients"))
    path = tmp_path / "flat.toml"
    path.write_text(tomli_w.dumps(d))
    assert SplashMaterial.load(path) == wood


def test_the_splash_model_imports_without_video_image_or_gl_libraries():
    # compositor.splash is pure numpy/scipy: importing it (and so the package) loads no I/O or GL
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys, compositor.splash; "
        "heavy = [m for m in ('av', 'OpenImageIO', 'cv2', 'moderngl') if m in sys.modules]; "
        "assert not heavy, heavy"
    )
    repo = Path(__file__).resolve().parents[2]
    subprocess.run([sys.executable, "-c", code], cwd=repo, check=True, timeout=60)
