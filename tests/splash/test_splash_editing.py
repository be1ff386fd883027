"""Editing (EGSR07 §6.3): blends (eq. 2), global biases, azimuthal bias (eq. 3), crowns."""

from __future__ import annotations

import numpy as np
import pytest

from compositor.errors import SettingsError
from compositor.splash import (
    SURFACE_KEYS,
    SplashMaterial,
    add_bias,
    azimuthal_scale,
    blend,
    crown_size_m,
    load_material,
)

A = np.linspace(0, 50, 11)[:, None]
P = np.linspace(0, 180, 37)[None, :]


def test_blend_at_beta_0_and_1_returns_the_inputs():
    wood, plastic = load_material("wood"), load_material("plastic")
    assert blend([wood, plastic], [1.0, 0.0]) == wood
    assert blend([wood, plastic], [0.0, 1.0]) == plastic


def test_blend_is_eq2_on_every_surface(dense_material):
    wood = load_material("wood")
    beta = 0.3
    m = blend([wood, dense_material], [1 - beta, beta], name="mix")
    for key in SURFACE_KEYS:
        expect = (1 - beta) * wood.evaluate_raw(key, A, P) + beta * dense_material.evaluate_raw(key, A, P)
        np.testing.assert_allclose(m.evaluate_raw(key, A, P), expect, rtol=1e-12, atol=1e-12)
    assert m.crown_height_mm == pytest.approx(0.7 * wood.crown_height_mm + 0.3 * 2.0)
    assert "eq. 2" in m.provenance


def test_blend_of_three_and_round_trip(tmp_path):
    ms = [load_material(n) for n in ("brick", "paper", "metal")]
    m = blend(ms, [0.5, 0.3, 0.2], name="three")
    assert SplashMaterial.load(m.save(tmp_path / "three.toml")) == m


@pytest.mark.parametrize("weights", [[0.5, 0.6], [-0.1, 1.1], [1.0]])
def test_blend_rejects_bad_weights(weights):
    with pytest.raises(SettingsError):
        blend([load_material("wood"), load_material("glass")], weights)


def test_global_bias_shifts_a_surface_everywhere(dense_material):
    m = add_bias(dense_material, {"mu_theta": 10.0, "mu_v": -100.0})
    np.testing.assert_allclose(
        m.evaluate_raw("mu_theta", A, P), dense_material.evaluate_raw("mu_theta", A, P) + 10.0
    )
    np.testing.assert_allclose(
        m.evaluate_raw("mu_v", A, P), dense_material.evaluate_raw("mu_v", A, P) - 100.0
    )
    np.testing.assert_array_equal(m.coefficients["sigma_N"], dense_material.coefficients["sigma_N"])
    with pytest.raises(SettingsError, match="unknown surface"):
        add_bias(dense_material, {"mu_x": 1.0})
    with pytest.raises(SettingsError, match="invalid material"):
        add_bias(dense_material, {"sigma_v": -1e4})


@pytest.mark.parametrize("S", [0.0, 0.5, 2.0, 3.7])
def test_azimuthal_scale_is_eq3_exactly(dense_material, S):
    m = azimuthal_scale(dense_material, S)
    for key in SURFACE_KEYS:
        ref90 = dense_material.evaluate_raw(key, A, 90.0)
        expect = ref90 + S * (dense_material.evaluate_raw(key, A, P) - ref90)
        np.testing.assert_allclose(m.evaluate_raw(key, A, P), expect, rtol=1e-10, atol=1e-9)
        assert m.coefficients[key].size == dense_material.coefficients[key].size


def test_azimuthal_scale_one_is_the_identity_and_zero_removes_phi(dense_material):
    assert azimuthal_scale(dense_material, 1.0) == dense_material
    flat = azimuthal_scale(dense_material, 0.0)
    for key in SURFACE_KEYS:
        v = flat.evaluate_raw(key, A, P)
        np.testing.assert_allclose(v, np.broadcast_to(v[:, :1], v.shape), rtol=1e-12)
    with pytest.raises(SettingsError):
        azimuthal_scale(dense_material, -1.0)


def test_edited_material_round_trips(tmp_path):
    m = azimuthal_scale(add_bias(load_material("wood"), {"mu_theta": 5.0}), 1.5, name="bouncy")
    assert SplashMaterial.load(m.save(tmp_path / "bouncy.toml")) == m


def test_crown_scaling_ratios():
    wood = load_material("wood")
    from compositor._constants import REFERENCE_DROP_RADIUS_M as A0
    from compositor._constants import REFERENCE_IMPACT_SPEED_M_S as V0

    h, r = crown_size_m(wood, A0, V0)
    assert h == pytest.approx(wood.crown_height_mm * 1e-3)
    assert r == pytest.approx(wood.crown_radius_mm * 1e-3)
    h, r = crown_size_m(wood, 16 * A0, V0)  # R ~ (2a)^(1/4), H ~ (2 a V^2)^(2/3)
    assert r == pytest.approx(2 * wood.crown_radius_mm * 1e-3)
    assert h == pytest.approx(16 ** (2 / 3) * wood.crown_height_mm * 1e-3)
    h, r = crown_size_m(wood, A0, np.array([8 * V0, 0.5 * V0]))
    np.testing.assert_allclose(r, np.array([2.0, 0.5 ** (1 / 3)]) * wood.crown_radius_mm * 1e-3)
    np.testing.assert_allclose(h, np.array([64 ** (2 / 3), 0.25 ** (2 / 3)]) * wood.crown_height_mm * 1e-3)
    with pytest.raises(SettingsError):
        crown_size_m(wood, -1.0, V0)
