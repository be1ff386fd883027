"""The sampler's counter-based random stream, its truncated-normal redraw, the kernel's inline
sine and cosine, and the recycled output blocks (issue 17)."""

from __future__ import annotations

import gc

import numpy as np
import pytest
from scipy import stats

from compositor import _buffers
from compositor.splash import SURFACE_KEYS, SURFACE_ORDERS, SplashMaterial, _stream
from compositor.splash import _sampler_kernels as kernels

_MASK = (1 << 64) - 1


def _splitmix64(seed: int, n: int) -> list[int]:
    """SplitMix64 as published (Steele, Lea & Flood 2014; Vigna's splitmix64.c), in Python ints."""
    out, x = [], seed
    for _ in range(n):
        x = (x + 0x9E3779B97F4A7C15) & _MASK
        z = x
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        out.append(z ^ (z >> 31))
    return out


def test_the_stream_is_splitmix64_in_numpy_and_in_the_kernel():
    # splitmix64.c from seed 0 starts 0xE220A8397B1DCDAF (the published test value).
    assert int(_stream.words(0, [0])[0]) == 0xE220A8397B1DCDAF
    key = 0x0123456789ABCDEF
    expected = _splitmix64(key, 1000)
    assert [int(w) for w in _stream.words(key, np.arange(1000))] == expected
    rng = np.random.default_rng(0)
    counters = rng.integers(0, 1 << 62, 200, dtype=np.uint64)
    ref = _stream.words(key, counters)
    got = [int(kernels._word(np.uint64(key), np.uint64(c))) for c in counters]
    assert got == [int(w) for w in ref]
    w = _stream.words(key, np.arange(5))
    assert np.array_equal(_stream.high_uniform(w), [kernels._high(x) for x in w])
    assert np.array_equal(_stream.low_uniform(w), [kernels._low(x) for x in w])


def test_stream_uniforms_are_uniform_and_their_halves_independent():
    w = _stream.words(_stream.draw_key(np.random.default_rng(7)), np.arange(200_000))
    hi, lo = _stream.high_uniform(w), _stream.low_uniform(w)
    assert 0.0 < min(hi.min(), lo.min()) and max(hi.max(), lo.max()) < 1.0
    assert stats.kstest(hi, "uniform").pvalue > 0.01
    assert stats.kstest(lo, "uniform").pvalue > 0.01
    # The pair on a 20 x 20 grid: chi-square against independence (400 cells, 500 per cell).
    counts, _, _ = np.histogram2d(hi, lo, bins=20, range=[[0, 1], [0, 1]])
    assert stats.chisquare(counts.ravel()).pvalue > 0.01
    # Consecutive words (the Box-Muller pair of one droplet uses two) are independent too.
    counts, _, _ = np.histogram2d(hi[:-1], hi[1:], bins=20, range=[[0, 1], [0, 1]])
    assert stats.chisquare(counts.ravel()).pvalue > 0.01


def test_stream_uniformity_check_catches_a_5_percent_distortion():
    w = _stream.words(_stream.draw_key(np.random.default_rng(7)), np.arange(200_000))
    hi = _stream.high_uniform(w)
    assert stats.kstest(hi**1.05, "uniform").pvalue < 1e-6


@pytest.mark.parametrize("mean, std", [(1000.0, 400.0), (300.0, 400.0), (-2000.0, 400.0)])
def test_kernel_truncated_normal_inversion_matches_scipy(mean, std):
    # positive_normal(u) is the upper-tail inverse of N(mean, std) truncated to > 0:
    # P(V > v) = u, i.e. scipy's truncnorm.isf. Acklam + one Halley step is exact to ~1e-15
    # relative; 1e-9 allows for scipy's own isf in the far tail (mean / std = -5).
    u = np.linspace(1e-6, 1 - 1e-6, 501)
    got = np.array([kernels.positive_normal(x, mean, std) for x in u])
    ref = stats.truncnorm.isf(u, -mean / std, np.inf, loc=mean, scale=std)
    np.testing.assert_allclose(got, ref, rtol=1e-9)
    assert np.all(got > 0)


def test_kernel_sincos_matches_numpy():
    x = np.concatenate([np.linspace(-20.0, 20.0, 40001), np.random.default_rng(1).uniform(-1e4, 1e4, 10000)])
    s, c = np.array([kernels.sincos(v) for v in x]).T
    # fdlibm's kernels: < 1 ulp on the reduced argument; the reduction adds ~1e-16 x |x| / (pi/2).
    tol = 4e-16 * (1.0 + np.abs(x) / (np.pi / 2))
    assert np.all(np.abs(s - np.sin(x)) <= tol)
    assert np.all(np.abs(c - np.cos(x)) <= tol)


def test_kernel_sine_and_cosine_of_a_turn_match_numpy():
    # sincos_turn(u) = (sin 2 pi u, cos 2 pi u), the Box-Muller angle: the quadrant from 4 u,
    # an exact remainder, one rounding in the product by pi/2 and fdlibm's kernels (< 1 ulp):
    # <= 3e-16 absolute. numpy's own sin(2 pi u) rounds 2 pi u first (<= 4.4e-16 x 2 pi u,
    # up to 2.8e-15 near u = 1, where sin's slope is 1): 3.2e-15 bounds the difference.
    w = _stream.words(12345, np.arange(20_000))
    u = np.concatenate([_stream.high_uniform(w), np.linspace(0.0, 1.0, 4097), [2.0**-33, 1 - 2.0**-33]])
    s, c = np.array([kernels.sincos_turn(v) for v in u]).T
    assert np.all(np.abs(s - np.sin(2 * np.pi * u)) <= 3.2e-15)
    assert np.all(np.abs(c - np.cos(2 * np.pi * u)) <= 3.2e-15)
    # Companion: a turn 1e-12 too long is far outside that bound.
    assert np.max(np.abs(s - np.sin(2 * np.pi * (1 + 1e-12) * u))) > 1e-13


def _constant_material(**values) -> SplashMaterial:
    coeffs = {k: np.zeros(6 if SURFACE_ORDERS[k] == 2 else 10) for k in SURFACE_KEYS}
    base = dict(
        mu_N=8.0, sigma_N=2.0, mu_v=2000.0, sigma_v=400.0, mu_theta=30.0, sigma_theta=8.0, shape_theta=0.0
    )
    base.update(values)
    for k, v in base.items():
        coeffs[k][0] = v
    m = SplashMaterial("flat", "misc", coeffs, 2.0, 3.0, False, "test fixture: constant surfaces")
    m.validate()
    return m


def _speeds(sampler, material):
    s = sampler(material, 0.0, np.random.default_rng(11), n_events=2500)
    return s.speed_m_s * 1e3  # mm/s


def test_speeds_follow_the_truncated_normal_when_many_are_redrawn(sampler):
    # mean / std = 0.75: 23 % of the Box-Muller speeds are <= 0 and redrawn by inversion (the
    # kernel's and the reference's own paths); the Gumbel elevation (shape 0) on its own branch.
    m = _constant_material(mu_v=300.0, sigma_v=400.0)
    v = _speeds(sampler, m)
    assert v.size > 15_000 and v.min() > 0
    law = stats.truncnorm(-300.0 / 400.0, np.inf, loc=300.0, scale=400.0)
    assert stats.kstest(v, law.cdf).pvalue > 0.01


def test_truncated_speed_check_catches_a_5_percent_error(sampler):
    v = _speeds(sampler, _constant_material(mu_v=300.0, sigma_v=400.0))
    law = stats.truncnorm(-315.0 / 400.0, np.inf, loc=315.0, scale=400.0)  # mean 5 % off
    assert stats.kstest(v, law.cdf).pvalue < 1e-3


def test_kernel_and_reference_agree_on_the_redrawn_speeds():
    from compositor.splash import sample_splashes

    m = _constant_material(mu_v=300.0, sigma_v=400.0)
    k = sample_splashes(m, 20.0, np.random.default_rng(3), n_events=300, backend="kernel")
    r = sample_splashes(m, 20.0, np.random.default_rng(3), n_events=300, backend="numpy")
    np.testing.assert_array_equal(k.event, r.event)
    # The kernel's law-precision log (<= 2e-9 relative, _sampler_kernels._log_law) moves a
    # Box-Muller speed by <= sigma |z| 1e-9 = 400 mm/s x 6.8 x 1e-9 = 3e-9 m/s; the redrawn ones
    # (Acklam-Halley against scipy's ndtri) agree to ~1e-13. 1e-8 m/s bounds both.
    np.testing.assert_allclose(k.speed_m_s, r.speed_m_s, rtol=0, atol=1e-8)


def test_reference_blocks_do_not_change_the_droplets(monkeypatch, wood):
    # Every droplet's uniforms are a function of (key, its index): the reference's block size
    # (and so the order it draws in) cannot change what it draws.
    from compositor.splash import sample_splashes, sampler

    a = sample_splashes(wood, 30.0, np.random.default_rng(4), n_events=200, backend="numpy")
    monkeypatch.setattr(sampler, "_BLOCK_DROPLETS", 1000)
    b = sample_splashes(wood, 30.0, np.random.default_rng(4), n_events=200, backend="numpy")
    assert a.n_droplets > 3000
    np.testing.assert_array_equal(a.event, b.event)
    np.testing.assert_array_equal(a.velocity_m_s, b.velocity_m_s)
    np.testing.assert_array_equal(a.radius_m, b.radius_m)


def test_a_recycled_block_is_never_shared_while_a_view_of_it_lives():
    n = 1237  # a size no other test asks for: the freed block is the only one that fits
    spec = [("a", np.int64, 0), ("b", np.float64, 3)]
    first = _buffers.columns(n, spec)
    keep = first["b"][10:20, 1]  # a view of a view
    keep[:] = 7.0
    del first
    gc.collect()
    second = _buffers.columns(n, spec)  # must not get the block `keep` still points into
    second["b"][:] = -1.0
    second["a"][:] = -1
    assert np.all(keep == 7.0)
    addr = second["a"].ctypes.data
    del second
    gc.collect()
    third = _buffers.columns(n, spec)  # the freed block comes back
    assert third["a"].ctypes.data == addr
    assert third["a"].ctypes.data % _buffers.ALIGN == 0 and third["b"].ctypes.data % _buffers.ALIGN == 0
