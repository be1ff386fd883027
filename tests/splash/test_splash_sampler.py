"""The sampler against its analytic laws (KS / chi-square, fixed seeds), with 5 %-off companions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from compositor._constants import REFERENCE_IMPACT_SPEED_M_S
from compositor.errors import SettingsError
from compositor.splash import load_material, local_frame
from compositor.splash.sampler import (
    _sector_mixture,
    inclination_fade,
    sample_droplet_radii,
    sample_gev,
    sample_truncated_normal,
    sector_count_pmf,
    sector_phi_cdf,
    sector_speed_cdf,
    sector_theta_cdf,
)

P_PASS = 1e-3  # a correct sampler fails a check with this probability at most
N_KS = 20000  # droplets per KS test


def scaled(material, key, factor):
    """The material with one surface scaled by ``factor`` everywhere (a parameter 5 % off)."""
    coeffs = {k: np.array(v) for k, v in material.coefficients.items()}
    coeffs[key] = coeffs[key] * factor
    return replace(material, coefficients=coeffs)


def sector_counts(s, phi_lo):
    """Per-event counts of both mirrored 20° sectors starting at |phi| = phi_lo."""
    out = []
    for sign in (1, -1):
        sel = np.floor((sign * s.phi_deg - phi_lo) / 20.0) == 0
        out.append(np.bincount(s.event[sel], minlength=s.n_events))
    return np.concatenate(out)


def in_sector(s, phi_lo):
    p = np.abs(s.phi_deg)
    return (p >= phi_lo) & (p < phi_lo + 20.0)


def count_chi2_pvalue(counts, material, alpha, centre):
    kmax = int(counts.max()) + 30
    k = np.arange(kmax + 1)
    pmf = sector_count_pmf(material, alpha, centre, k)
    pmf[-1] += 1 - pmf.sum()
    observed = np.bincount(counts, minlength=kmax + 1)[: kmax + 1].astype(float)
    expected = pmf * counts.size
    # Pool the tails so every cell expects >= 5.
    obs_cells, exp_cells, o_acc, e_acc = [], [], 0.0, 0.0
    for o, e in zip(observed, expected, strict=True):
        o_acc += o
        e_acc += e
        if e_acc >= 5:
            obs_cells.append(o_acc)
            exp_cells.append(e_acc)
            o_acc = e_acc = 0.0
    obs_cells[-1] += o_acc
    exp_cells[-1] += e_acc
    exp_cells = np.array(exp_cells) * (sum(obs_cells) / sum(exp_cells))
    return stats.chisquare(obs_cells, exp_cells).pvalue


def subsample(x, rng, n=N_KS):
    return x if x.size <= n else rng.choice(x, n, replace=False)


# (material, alpha, sector lower edge) where the chance of dropping a droplet is negligible,
# so that the per-sector count is the drawn count.
COUNT_CASES = [("wood", 0.0, 80.0), ("plastic", 30.0, 0.0), ("paper", 45.0, 120.0)]


@pytest.mark.parametrize(("name", "alpha", "lo"), COUNT_CASES)
def test_counts_per_sector_follow_the_rounded_gaussian(sampler, name, alpha, lo):
    m = load_material(name)
    mix = _sector_mixture(m, alpha, lo, 5.0, 4, 16)
    assert mix["p_keep"].min() > 0.9999
    n_events = 6000 if name != "plastic" else 20000
    s = sampler(m, alpha, np.random.default_rng(11), n_events=n_events)
    counts = sector_counts(s, lo)
    assert count_chi2_pvalue(counts, m, alpha, lo + 10.0) > P_PASS
    # Companion: the same check with mu_N 5 % off fails.
    assert count_chi2_pvalue(counts, scaled(m, "mu_N", 1.05), alpha, lo + 10.0) < P_PASS
    assert count_chi2_pvalue(counts, scaled(m, "sigma_N", 1.05), alpha, lo + 10.0) < 0.05


SPEED_THETA_CASES = [
    ("wood", 0.0, 80.0),
    ("wood", 30.0, 0.0),
    ("wood", 30.0, 160.0),
    ("paper", 45.0, 120.0),
    ("mud", 20.0, 120.0),
]


@pytest.mark.parametrize(("name", "alpha", "lo"), SPEED_THETA_CASES)
def test_speed_and_elevation_follow_their_laws(sampler, name, alpha, lo):
    m = load_material(name)
    rng = np.random.default_rng(5)
    # 1600 impacts: every case fills the N_KS droplets of its KS tests. (800 left mud's sector
    # at ~10,000 droplets, where the regenerated preset's wider elevation law, sigma_theta 9.0
    # deg against 7.9, leaves the 5 % mu_theta companion at p ~ 1e-2..1e-7 over seeds.)
    s = sampler(m, alpha, rng, n_events=1600)
    sel = in_sector(s, lo)
    v = subsample(s.speed_m_s[sel], rng)
    th = subsample(s.theta_deg[sel], rng)
    assert v.size >= 5000 and th.size >= 5000

    def v_p(mat):
        return stats.kstest(v, lambda x: sector_speed_cdf(mat, alpha, lo, x)).pvalue

    def th_p(mat):
        return stats.kstest(th, lambda x: sector_theta_cdf(mat, alpha, lo, x)).pvalue

    assert v_p(m) > P_PASS
    assert th_p(m) > P_PASS
    # Companions: mu_v, mu_theta, sigma_theta 5 % off fail.
    assert v_p(scaled(m, "mu_v", 1.05)) < P_PASS
    assert th_p(scaled(m, "mu_theta", 1.05)) < P_PASS
    assert th_p(scaled(m, "sigma_theta", 1.05)) < 0.05


def test_elevation_law_includes_the_into_surface_truncation(sampler, wood):
    # Up-slope at 30 deg a droplet must rise above ~30 deg; the sample has no lower ones.
    s = sampler(wood, 30.0, np.random.default_rng(3), n_events=300)
    up = np.abs(s.phi_deg) > 175
    assert s.theta_deg[up].min() > 29.0
    assert np.all(
        np.einsum("ij,j->i", s.velocity_local_m_s[up], [np.sin(np.radians(30)), 0, np.cos(np.radians(30))])
        > 0
    )


def test_azimuth_uniform_inside_sub_bins(sampler, wood):
    rng = np.random.default_rng(8)
    s = sampler(wood, 0.0, rng, n_events=300)
    frac = subsample(np.mod(s.phi_deg, 5.0), rng)
    assert stats.kstest(frac, stats.uniform(0, 5.0).cdf).pvalue > P_PASS
    assert stats.kstest(frac, stats.uniform(0, 5.25).cdf).pvalue < P_PASS  # 5 % off


def test_head_on_isotropy(sampler, wood):
    rng = np.random.default_rng(9)
    s = sampler(wood, 0.0, rng, n_events=300)
    phi = subsample(s.phi_deg, rng)
    assert stats.kstest(phi, stats.uniform(-180, 360).cdf).pvalue > P_PASS
    assert stats.kstest(phi, stats.uniform(-180, 378).cdf).pvalue < P_PASS  # 5 % off
    front = np.abs(s.phi_deg) < 90
    for q in (s.speed_m_s, s.theta_deg):
        a, b = subsample(q[front], rng, 8000), subsample(q[~front], rng, 8000)
        assert stats.ks_2samp(a, b).pvalue > P_PASS


def test_mirror_symmetry_of_samples(sampler, wood):
    rng = np.random.default_rng(10)
    s = sampler(wood, 30.0, rng, n_events=600)
    pos = s.phi_deg > 0
    assert stats.ks_2samp(subsample(s.phi_deg[pos], rng), subsample(-s.phi_deg[~pos], rng)).pvalue > P_PASS
    for q in (s.speed_m_s, s.theta_deg):
        assert stats.ks_2samp(subsample(q[pos], rng), subsample(q[~pos], rng)).pvalue > P_PASS
    vy = s.velocity_local_m_s[:, 1]
    assert abs(vy.mean()) < 4 * vy.std() / np.sqrt(vy.size)


@pytest.mark.parametrize("name", ["wood", "paper", "plastic", "mud", "metal"])
def test_inclination_at_30_more_faster_flatter_down_slope(sampler, name):
    m = load_material(name)
    s = sampler(m, 30.0, np.random.default_rng(12), n_events=800)
    down, up = in_sector(s, 0.0), in_sector(s, 160.0)
    assert down.sum() > 1.2 * up.sum()
    assert s.speed_m_s[down].mean() > 1.1 * s.speed_m_s[up].mean()
    assert s.theta_deg[down].mean() < s.theta_deg[up].mean() - 5.0


def test_reference_wood_head_on_numbers(sampler, wood):
    s = sampler(wood, 0.0, np.random.default_rng(0), n_events=2000)
    assert s.n_droplets / 2000 == pytest.approx(17.02 * 18, rel=0.02)
    assert s.speed_m_s.mean() == pytest.approx(1.7157, rel=0.005)


def test_count_scales_with_impact_speed_squared(sampler, wood):
    rng = np.random.default_rng(13)
    base = sampler(wood, 0.0, rng, n_events=1500).n_droplets
    fast = sampler(
        wood, 0.0, rng, n_events=1500, impact_speed_m_s=np.sqrt(2) * REFERENCE_IMPACT_SPEED_M_S
    ).n_droplets
    assert fast / base == pytest.approx(2.0, rel=0.02)


def test_fade_above_50_degrees(sampler, wood):
    assert inclination_fade(50.0) == 1.0 and inclination_fade(90.0) == 0.0
    assert inclination_fade(70.0) == pytest.approx(0.5)
    rng = np.random.default_rng(14)
    at50 = sampler(wood, 50.0, rng, n_events=1500)
    at70 = sampler(wood, 70.0, rng, n_events=1500)
    drawn50 = at50.n_droplets + at50.n_dropped
    drawn70 = at70.n_droplets + at70.n_dropped
    assert drawn70 / drawn50 == pytest.approx(0.5, rel=0.03)
    assert sampler(wood, 90.0, rng, n_events=50).n_droplets == 0


def test_sample_structure_and_determinism(sampler, wood):
    a = sampler(wood, 20.0, np.random.default_rng(1), n_events=50)
    b = sampler(wood, 20.0, np.random.default_rng(1), n_events=50)
    for f in ("event", "droplet", "phi_deg", "theta_deg", "speed_m_s", "radius_m"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert np.all(np.diff(a.event) >= 0)
    counts = a.counts_per_event()
    starts = np.cumsum(counts) - counts
    np.testing.assert_array_equal(a.droplet, np.arange(a.n_droplets) - starts[a.event])
    assert np.all((a.phi_deg > -180) & (a.phi_deg <= 180))
    np.testing.assert_allclose(np.linalg.norm(a.velocity_local_m_s, axis=1), a.speed_m_s)
    th = np.radians(a.theta_deg)
    np.testing.assert_allclose(a.velocity_local_m_s[:, 2], a.speed_m_s * np.sin(th))
    assert a.velocity_m_s is a.velocity_local_m_s


def test_local_frame_is_orthonormal_and_gives_alpha():
    rng = np.random.default_rng(2)
    n = rng.normal(size=(200, 3))
    d = rng.normal(size=(200, 3))
    x, y, md, alpha = local_frame(n, d)
    for u in (x, y, md):
        np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", x, md), 0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", x, y), 0, atol=1e-12)
    nn = n / np.linalg.norm(n, axis=1)[:, None]
    np.testing.assert_allclose(np.cos(np.radians(alpha)), np.einsum("ij,ij->i", nn, md))
    assert np.all(np.einsum("ij,ij->i", nn, x) >= -1e-12)  # x_hat points down-slope
    x0, y0, md0, a0 = local_frame([[0, -1, 0]], [[0, 1, 0]])  # head-on
    assert a0[0] == 0 and abs(x0[0] @ md0[0]) < 1e-12


def test_camera_frame_velocities_leave_the_surface(sampler, wood):
    # Wind: drops fall obliquely on level ground (camera frame, up = -y).
    rng = np.random.default_rng(4)
    e = 40
    normal = np.tile([0.0, -1.0, 0.0], (e, 1))
    fall = np.tile([np.sin(np.radians(30)), np.cos(np.radians(30)), 0.0], (e, 1))
    s = sampler(wood, None, rng, normal=normal, fall_direction=fall)
    assert np.all(np.einsum("ij,j->i", s.velocity_m_s, normal[0]) > 0)
    x, y, md, alpha = local_frame(normal, fall)
    np.testing.assert_allclose(alpha, 30.0)
    rebuilt = (
        s.velocity_local_m_s[:, :1] * x[s.event]
        + s.velocity_local_m_s[:, 1:2] * y[s.event]
        + s.velocity_local_m_s[:, 2:] * md[s.event]
    )
    np.testing.assert_allclose(s.velocity_m_s, rebuilt)
    # Equivalent to a vertical drop on a 30 deg slope (EGSR07 §6.1): the same droplets. The
    # inclination from the frame is 30° only to within 1e-14, and every drawn quantity (the
    # azimuth too: it shares its uniform with the sub-bin, whose weights depend on alpha)
    # moves by that much; the droplet counts and events are identical.
    t = sampler(wood, 30.0, np.random.default_rng(4), n_events=e)
    np.testing.assert_array_equal(s.event, t.event)
    for key in ("phi_deg", "theta_deg", "speed_m_s", "radius_m"):
        np.testing.assert_allclose(getattr(s, key), getattr(t, key), rtol=1e-12, atol=1e-12, err_msg=key)


def test_droplet_radii_lognormal_with_documented_median():
    rng = np.random.default_rng(6)
    r = sample_droplet_radii(np.full(20000, 1e-3), rng)
    assert stats.kstest(r, stats.lognorm(s=0.5, scale=1e-4).cdf).pvalue > P_PASS
    assert stats.kstest(r, stats.lognorm(s=0.5, scale=1.05e-4).cdf).pvalue < P_PASS


def test_gev_sampler_matches_scipy_convention():
    rng = np.random.default_rng(7)
    for shape in (-0.609, 0.0, 0.05, 0.3):
        x = sample_gev(np.full(20000, 30.0), np.full(20000, 10.0), np.full(20000, shape), rng)
        assert stats.kstest(x, stats.genextreme(c=-shape, loc=30, scale=10).cdf).pvalue > P_PASS
        assert stats.kstest(x, stats.genextreme(c=-shape, loc=31.5, scale=10).cdf).pvalue < P_PASS


def test_truncated_normal_sampler():
    rng = np.random.default_rng(15)
    # Heavy truncation (mean/std = 0.75): the law is the truncated one, not the plain Gaussian.
    x = sample_truncated_normal(np.full(20000, 300.0), np.full(20000, 400.0), rng)
    assert x.min() > 0
    law = stats.truncnorm(a=-300 / 400, b=np.inf, loc=300, scale=400)
    assert stats.kstest(x, law.cdf).pvalue > P_PASS
    assert stats.kstest(x, stats.norm(300, 400).cdf).pvalue < P_PASS
    # Splash-like (mean/std = 2.5) with a 5 % companion on the mean.
    y = sample_truncated_normal(np.full(20000, 1000.0), np.full(20000, 400.0), rng)
    assert stats.kstest(y, stats.truncnorm(a=-2.5, b=np.inf, loc=1000, scale=400).cdf).pvalue > P_PASS
    off = stats.truncnorm(a=-1050 / 400, b=np.inf, loc=1050, scale=400)
    assert stats.kstest(y, off.cdf).pvalue < P_PASS
    # Extreme truncation falls back to inversion and stays exact.
    z = sample_truncated_normal(np.full(5000, -2000.0), np.full(5000, 400.0), rng)
    assert z.min() > 0
    assert stats.kstest(z, stats.truncnorm(a=5.0, b=np.inf, loc=-2000, scale=400).cdf).pvalue > P_PASS


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(alpha_deg=10.0),  # scalar alpha without n_events
        dict(alpha_deg=10.0, n_events=5, subbin_deg=7.0),
        dict(alpha_deg=-1.0, n_events=5),
        dict(alpha_deg=None, normal=[[0, 0, 1]]),
        dict(alpha_deg=10.0, n_events=5, impact_speed_m_s=[1.0, 2.0]),
        dict(alpha_deg=10.0, n_events=5, backend="gpu"),
    ],
)
def test_bad_arguments_raise_settings_error(sampler, wood, kwargs):
    kwargs = dict(kwargs)  # the parametrised dict is shared by both backends' runs
    alpha = kwargs.pop("alpha_deg")
    with pytest.raises(SettingsError):
        sampler(wood, alpha, np.random.default_rng(0), **kwargs)


def test_mixed_inclinations_in_one_call_match_separate_calls(sampler, wood):
    rng = np.random.default_rng(16)
    alpha = np.tile([0.0, 30.0, 70.0], 600)
    s = sampler(wood, alpha, rng)
    c = s.counts_per_event()
    for a in (0.0, 30.0, 70.0):
        alone = sampler(wood, a, rng, n_events=600).counts_per_event()
        assert c[alpha == a].mean() == pytest.approx(alone.mean(), rel=0.03)
        ks = stats.ks_2samp(s.theta_deg[alpha[s.event] == a], sampler(wood, a, rng, n_events=200).theta_deg)
        assert ks.pvalue > P_PASS
    empty = sampler(wood, 10.0, rng, n_events=0)
    assert empty.n_droplets == 0 and empty.velocity_local_m_s.shape == (0, 3)


@pytest.mark.parametrize(
    ("name", "alpha", "lo"), [("wood", 30.0, 0.0), ("paper", 45.0, 120.0), ("metal", 20.0, 80.0)]
)
def test_azimuth_inside_a_sector_follows_its_law(sampler, name, alpha, lo):
    m = load_material(name)
    rng = np.random.default_rng(17)
    s = sampler(m, alpha, rng, n_events=800)
    phi = subsample(np.abs(s.phi_deg[in_sector(s, lo)]), rng)
    assert phi.size >= 5000
    assert stats.kstest(phi, lambda x: sector_phi_cdf(m, alpha, lo, x)).pvalue > P_PASS
    # Companion: the sector's azimuth range 5 % off (sub-bins of 5.25 deg instead of 5).
    assert stats.kstest(phi, lambda x: sector_phi_cdf(m, alpha, lo, lo + (x - lo) / 1.05)).pvalue < P_PASS
