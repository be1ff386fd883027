"""Fresnel, Snell and the dielectric ray tracer against closed-form optics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compositor._constants import WATER_REFRACTIVE_INDEX as N_WATER
from compositor.optics.dielectric import Sphere, fresnel_unpolarised, refract, trace_dielectric


def test_fresnel_at_normal_incidence():
    f0 = ((N_WATER - 1) / (N_WATER + 1)) ** 2
    assert float(fresnel_unpolarised(1.0, 1.0, N_WATER)) == pytest.approx(f0, rel=1e-12)
    assert float(fresnel_unpolarised(1.0, N_WATER, 1.0)) == pytest.approx(f0, rel=1e-12)
    assert f0 == pytest.approx(0.0204, abs=1e-4)


def test_fresnel_grazing_and_total_internal_reflection():
    assert float(fresnel_unpolarised(1e-9, 1.0, N_WATER)) == pytest.approx(1.0, abs=1e-6)
    critical = math.asin(1.0 / N_WATER)
    inside = fresnel_unpolarised(np.cos([critical + 0.01, 1.2]), N_WATER, 1.0)
    np.testing.assert_array_equal(inside, 1.0)
    assert float(fresnel_unpolarised(math.cos(critical - 0.05), N_WATER, 1.0)) < 1.0


def test_fresnel_is_reciprocal():
    theta_i = np.linspace(0.0, 1.5, 50)
    theta_t = np.arcsin(np.sin(theta_i) / N_WATER)
    np.testing.assert_allclose(
        fresnel_unpolarised(np.cos(theta_i), 1.0, N_WATER),
        fresnel_unpolarised(np.cos(theta_t), N_WATER, 1.0),
        rtol=1e-10,
    )


def test_brewster_angle_has_only_s_reflection():
    theta_b = math.atan(N_WATER)
    ci = math.cos(theta_b)
    ct = math.cos(math.asin(math.sin(theta_b) / N_WATER))
    rs = (ci - N_WATER * ct) / (ci + N_WATER * ct)
    assert float(fresnel_unpolarised(ci, 1.0, N_WATER)) == pytest.approx(0.5 * rs * rs, rel=1e-10)


def test_refraction_obeys_snell_in_the_plane_of_incidence():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = -np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = np.broadcast_to([0.0, 0.0, 1.0], d.shape)
    t, tir = refract(d, n, 1.0 / N_WATER)
    assert not tir.any()
    sin_i = np.linalg.norm(np.cross(d, n), axis=1)
    sin_t = np.linalg.norm(np.cross(t, n), axis=1)
    np.testing.assert_allclose(sin_t, sin_i / N_WATER, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", np.cross(d, n), t), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)


def _single_ray(b: float, radiance_fn, bounces: int = 4) -> float:
    o = np.array([[b, 0.0, -3.0]])
    d = np.array([[0.0, 0.0, 1.0]])
    rad, hit = trace_dielectric(o, d, Sphere(1.0), radiance_fn, max_internal_bounces=bounces)
    assert hit[0]
    return float(rad[0, 0])


@pytest.mark.parametrize("b", [0.2, 0.5, 0.8])
def test_sphere_paths_have_the_textbook_deviations_and_weights(b):
    """Direct transmission deviates by 2(i - t) toward the axis with weight (1 - F)^2; the
    primary-rainbow path by pi + 2i - 4t with weight (1 - F)^2 F (Born & Wolf; Nussenzveig 1977)."""
    ti = math.asin(b)
    tt = math.asin(b / N_WATER)
    f = float(fresnel_unpolarised(math.cos(ti), 1.0, N_WATER))

    def cone(cos_dev, x_sign):
        def fn(dirs):
            ok = np.abs(dirs[:, 2] - cos_dev) < 1e-7
            if x_sign:
                ok &= np.sign(dirs[:, 0]) == x_sign
            return np.repeat(ok[:, None].astype(float), 3, axis=1)

        return fn

    d1 = 2 * (ti - tt)
    assert _single_ray(b, cone(math.cos(d1), -1.0)) == pytest.approx((1 - f) ** 2, rel=1e-6)
    d2 = math.pi + 2 * ti - 4 * tt
    assert _single_ray(b, cone(math.cos(d2), 0.0)) == pytest.approx((1 - f) ** 2 * f, rel=1e-6)
    # the external reflection leaves at pi - 2i from the incident direction
    d0 = math.pi - 2 * ti
    assert _single_ray(b, cone(math.cos(d0), 1.0)) == pytest.approx(f, rel=1e-6)


def test_lossless_sphere_in_a_uniform_environment_has_its_radiance():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-1, 1, size=(5000, 2))
    o = np.column_stack([xy, np.full(5000, -3.0)])
    d = np.broadcast_to([0.0, 0.0, 1.0], o.shape)
    rad, hit = trace_dielectric(o, d, Sphere(1.0), lambda v: np.full((len(v), 3), 2.5))
    np.testing.assert_array_equal(hit, np.hypot(xy[:, 0], xy[:, 1]) < 1.0)
    np.testing.assert_allclose(rad[hit], 2.5, rtol=1e-12)
    np.testing.assert_array_equal(rad[~hit], 0.0)


def test_missed_rays_are_reported():
    o = np.array([[2.0, 0.0, -3.0], [0.0, 0.0, -3.0]])
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    _, hit = trace_dielectric(o, d, Sphere(1.0), lambda v: np.ones((len(v), 3)))
    assert hit.tolist() == [False, True]
