"""Oscillating-drop shape: Brandes axis ratio, Rayleigh frequencies, the marching ray tracer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compositor.optics.dielectric import Sphere, trace_dielectric
from compositor.rain.shape import (
    P31_BOUND,
    OscillatingDrop,
    brandes_axis_ratio,
    oblateness_from_axis_ratio,
    rayleigh_angular_frequency_rad_s,
)

# local frame = tracing frame: x mode axis, z symmetry axis
EYE = np.eye(3)


def test_brandes_axis_ratio_values_and_trend():
    assert float(brandes_axis_ratio(1.6)) == pytest.approx(0.962, abs=1e-3)
    d = np.linspace(1.0, 6.0, 51)
    q = brandes_axis_ratio(d)
    assert np.all(np.diff(q) < 0) and q[0] < 1.0 and 0.6 < q[-1] < 0.75


def test_oblateness_reproduces_the_axis_ratio():
    q = np.array([0.7, 0.9, 0.962, 1.0])
    eps = oblateness_from_axis_ratio(q)
    np.testing.assert_allclose((1 + eps) / (1 - eps / 2), q, rtol=1e-12)


def test_rayleigh_frequencies():
    a = 1e-3
    w2 = rayleigh_angular_frequency_rad_s(2, a)
    assert w2 == pytest.approx(math.sqrt(8 * 0.0728 / (1000 * a**3)))
    assert w2 / (2 * math.pi) == pytest.approx(121.5, abs=0.5)  # Hz, a 2 mm drop
    assert rayleigh_angular_frequency_rad_s(3, a) / w2 == pytest.approx(math.sqrt(30 / 8))
    assert rayleigh_angular_frequency_rad_s(2, 2 * a) == pytest.approx(w2 / 2**1.5)


def test_p31_bound_is_the_maximum():
    x = np.linspace(-1, 1, 200001)
    assert np.abs(1.5 * (5 * x * x - 1) * np.sqrt(1 - x * x)).max() == pytest.approx(P31_BOUND, rel=1e-8)


def _rays(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1.2, 1.2, size=(n, 2))
    o = np.column_stack([xy[:, 0], np.full(n, -3.0), xy[:, 1]])
    d = np.broadcast_to([0.0, 1.0, 0.0], o.shape).copy()
    return o, d


def _patchy(dirs):
    return np.stack([1 + dirs[:, 0] ** 3, 0.5 + 0.5 * dirs[:, 2], np.exp(dirs[:, 1])], axis=1)


def test_undeformed_drop_traces_like_the_analytic_sphere():
    o, d = _rays(3000)
    zeros = np.zeros(len(o))
    rad_m, hit_m = trace_dielectric(o, d, OscillatingDrop(EYE, zeros, zeros), _patchy)
    rad_s, hit_s = trace_dielectric(o, d, Sphere(1.0), _patchy)
    rim = np.abs(np.hypot(o[:, 0], o[:, 2]) - 1.0) < 1e-3
    np.testing.assert_array_equal(hit_m[~rim], hit_s[~rim])
    both = hit_m & hit_s & ~rim
    np.testing.assert_allclose(rad_m[both], rad_s[both], atol=2e-3)
    assert np.median(np.abs(rad_m[both] - rad_s[both])) < 1e-5


def test_oblate_drop_silhouette_has_the_axis_ratio():
    eps = float(oblateness_from_axis_ratio(0.8))
    n = 4001
    s = np.linspace(-1.2, 1.2, n)
    surf = OscillatingDrop(EYE, np.full(n, eps), np.zeros(n))
    d = np.broadcast_to([0.0, 1.0, 0.0], (n, 3))
    polar = np.column_stack([np.zeros(n), np.full(n, -3.0), s])  # along the symmetry axis
    equat = np.column_stack([s, np.full(n, -3.0), np.zeros(n)])
    h_polar = np.abs(s[np.isfinite(surf.entry(polar, d))]).max()
    h_equat = np.abs(s[np.isfinite(surf.entry(equat, d))]).max()
    assert h_polar == pytest.approx(1 + eps, abs=1e-3)
    assert h_equat == pytest.approx(1 - eps / 2, abs=1e-3)
    assert h_polar / h_equat == pytest.approx(0.8, abs=2e-3)


def test_normals_are_the_gradient_of_the_implicit_surface():
    o, d = _rays(500, seed=2)
    c2 = np.full(len(o), -0.05)
    c3 = np.full(len(o), 0.03)
    surf = OscillatingDrop(EYE, c2, c3)
    t = surf.entry(o, d)
    ok = np.isfinite(t)
    p = o[ok] + t[ok, None] * d[ok]
    n = surf.subset(np.nonzero(ok)[0]).normal(p)
    h = 1e-6
    grad = np.stack(
        [
            (surf._f(p + h * e, c2[ok], c3[ok]) - surf._f(p - h * e, c2[ok], c3[ok])) / (2 * h)
            for e in np.eye(3)
        ],
        axis=1,
    )
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    np.testing.assert_allclose(n, grad, atol=1e-6)
    np.testing.assert_allclose(surf._f(p, c2[ok], c3[ok]), 0.0, atol=1e-4)


def test_deformed_drop_is_lossless_in_a_uniform_environment():
    o, d = _rays(2000, seed=3)
    rng = np.random.default_rng(4)
    surf = OscillatingDrop(EYE, rng.uniform(-0.08, 0.04, len(o)), rng.uniform(-0.02, 0.02, len(o)))
    rad, hit = trace_dielectric(o, d, surf, lambda v: np.ones((len(v), 3)))
    assert hit.sum() > 1000
    np.testing.assert_allclose(rad[hit], 1.0, rtol=1e-9)
