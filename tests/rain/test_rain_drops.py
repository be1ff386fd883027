"""Drop sizes (Marshall–Palmer) and fall speeds (Atlas et al. 1973)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from compositor.errors import SettingsError
from compositor.rain import drops

RATE_MM_H = 10.0


def _rate_with_lambda_scaled(rate_mm_h: float, factor: float) -> float:
    """The rain rate whose Marshall–Palmer slope is ``factor`` times that of ``rate_mm_h``."""
    return rate_mm_h * factor ** (1.0 / drops.MARSHALL_PALMER_LAMBDA_EXPONENT)


#: Marshall & Palmer (1948), J. Meteorol. 5, 165, in the paper's own units: N0 = 0.08 cm^-4,
#: Lambda = 41 R^-0.21 cm^-1 (R in mm/h), and Lambda worked out by hand from that formula at
#: four rates (four significant digits, so compared at rel 5e-4).
MP48_N0_PER_CM4 = 0.08
MP48_LAMBDA_PER_CM = {1.0: 41.00, 10.0: 25.28, 25.0: 20.86, 100.0: 15.59}


def test_lambda_formula():
    # cm^-1 -> mm^-1: divide by 10; an error of 5 % in the slope is 100x the tolerance
    for rate_mm_h, lam_per_cm in MP48_LAMBDA_PER_CM.items():
        assert drops.marshall_palmer_lambda_per_mm(rate_mm_h) == pytest.approx(lam_per_cm / 10.0, rel=5e-4)
    # N0: 0.08 cm^-3 per cm of diameter = 0.08e6 m^-3 per 10 mm = 8000 m^-3 mm^-1; untruncated,
    # the number density is N0 / Lambda
    n0_per_m3_mm = MP48_N0_PER_CM4 * 1e6 / 10.0
    for rate_mm_h, lam_per_cm in MP48_LAMBDA_PER_CM.items():
        expected = n0_per_m3_mm / (lam_per_cm / 10.0)
        assert drops.number_density_per_m3(rate_mm_h, 1e-9, 50.0) == pytest.approx(expected, rel=5e-4)


@pytest.mark.parametrize("rate_mm_h", [1.0, 10.0, 25.0, 100.0])
def test_mean_fall_speed_is_the_number_weighted_quadrature(rate_mm_h):
    lam = drops.marshall_palmer_lambda_per_mm(rate_mm_h)
    a, b = drops.D_MIN_MM, drops.D_MAX_MM
    num, _ = integrate.quad(lambda d: math.exp(-lam * d) * float(drops.terminal_speed_m_s(d)), a, b)
    den, _ = integrate.quad(lambda d: math.exp(-lam * d), a, b)
    # quad's own error is ~1e-14 relative on these smooth integrands
    assert drops.mean_terminal_speed_m_s(rate_mm_h) == pytest.approx(num / den, rel=1e-10)


@pytest.mark.parametrize("rate_mm_h", [1.0, 25.0, 100.0])
def test_mean_fall_speed_agrees_with_the_monte_carlo_it_replaced(rate_mm_h):
    """The 20,000-sample estimate impacts used before the closed form, within 4 standard errors."""
    from compositor.impacts._impacts import STREAM_RAIN_IMPACTS, keyed_rng

    v = drops.terminal_speed_m_s(
        drops.sample_diameters_mm(keyed_rng(0, STREAM_RAIN_IMPACTS), 20_000, rate_mm_h, flux_weighted=False)
    )
    standard_error = v.std(ddof=1) / math.sqrt(v.size)  # ~0.25 % of the mean
    closed = drops.mean_terminal_speed_m_s(rate_mm_h)
    assert abs(v.mean() - closed) < 4.0 * standard_error
    # the companion: a mean speed 5 % off is ~20 standard errors away
    assert abs(v.mean() - 1.05 * closed) > 4.0 * standard_error


@pytest.mark.parametrize(
    ("d_mm", "v_m_s"), list(zip(drops.GUNN_KINZER_DIAMETER_MM, drops.GUNN_KINZER_SPEED_M_S, strict=True))
)
def test_atlas_matches_gunn_kinzer_within_3_percent(d_mm, v_m_s):
    assert float(drops.terminal_speed_m_s(d_mm)) == pytest.approx(v_m_s, rel=0.03)


def test_terminal_speed_is_increasing_and_non_negative():
    d = np.linspace(0.0, 8.0, 400)
    v = drops.terminal_speed_m_s(d)
    assert np.all(v >= 0.0)
    assert np.all(np.diff(v) >= 0.0)
    assert v[-1] < drops.ATLAS_A_M_S


def test_number_density_and_flux_match_numerical_integrals():
    lam = drops.marshall_palmer_lambda_per_mm(RATE_MM_H)

    def n(d):
        return drops.MARSHALL_PALMER_N0_PER_M3_MM * math.exp(-lam * d)

    a, b = drops.D_MIN_MM, drops.D_MAX_MM
    dens, _ = integrate.quad(n, a, b)
    flux, _ = integrate.quad(lambda d: n(d) * float(drops.terminal_speed_m_s(d)), a, b)
    assert drops.number_density_per_m3(RATE_MM_H) == pytest.approx(dens, rel=1e-10)
    assert drops.drop_flux_per_m2_s(RATE_MM_H) == pytest.approx(flux, rel=1e-10)
    # without truncation the density is N0 / Lambda (~3800 per m^3 at 25 mm/h)
    assert drops.number_density_per_m3(25.0, 1e-9, 50.0) == pytest.approx(8000 / (4.1 * 25**-0.21))


def test_mean_squared_radius_matches_quadrature():
    lam = drops.marshall_palmer_lambda_per_mm(RATE_MM_H)
    a, b = drops.D_MIN_MM, drops.D_MAX_MM
    num, _ = integrate.quad(lambda d: (d / 2 * 1e-3) ** 2 * math.exp(-lam * d), a, b)
    den, _ = integrate.quad(lambda d: math.exp(-lam * d), a, b)
    assert drops.mean_squared_radius_m2(RATE_MM_H) == pytest.approx(num / den, rel=1e-9)


def test_pdf_integrates_to_one_and_matches_cdf():
    d = np.linspace(drops.D_MIN_MM, drops.D_MAX_MM, 20001)
    for flux in (False, True):
        pdf = drops.diameter_pdf_per_mm(d, RATE_MM_H, flux_weighted=flux)
        cdf = drops.diameter_cdf(d, RATE_MM_H, flux_weighted=flux)
        assert integrate.trapezoid(pdf, d) == pytest.approx(1.0, rel=1e-6)
        np.testing.assert_allclose(cdf[[0, -1]], [0.0, 1.0], atol=1e-12)
        num = integrate.cumulative_trapezoid(pdf, d, initial=0.0)
        np.testing.assert_allclose(num, cdf, atol=1e-6)


def _ks_pvalue(flux_weighted: bool, cdf_rate_mm_h: float) -> float:
    rng = np.random.default_rng(20240611)
    sample = drops.sample_diameters_mm(rng, 200_000, RATE_MM_H, flux_weighted=flux_weighted)
    assert sample.min() >= drops.D_MIN_MM and sample.max() <= drops.D_MAX_MM
    return stats.kstest(
        sample, lambda x: drops.diameter_cdf(x, cdf_rate_mm_h, flux_weighted=flux_weighted)
    ).pvalue


@pytest.mark.parametrize("flux_weighted", [False, True])
def test_sampled_diameters_follow_marshall_palmer(flux_weighted):
    assert _ks_pvalue(flux_weighted, RATE_MM_H) > 0.01


@pytest.mark.parametrize("flux_weighted", [False, True])
def test_ks_check_rejects_a_slope_5_percent_off(flux_weighted):
    assert _ks_pvalue(flux_weighted, _rate_with_lambda_scaled(RATE_MM_H, 1.05)) < 1e-4


def test_flux_weighting_favours_large_drops():
    rng = np.random.default_rng(3)
    vol = drops.sample_diameters_mm(rng, 50_000, RATE_MM_H)
    hit = drops.sample_diameters_mm(rng, 50_000, RATE_MM_H, flux_weighted=True)
    assert hit.mean() > vol.mean() + 0.1


def test_optical_depth_is_linear_in_depth_range():
    t1 = drops.rain_optical_depth(25.0, 1.0)
    assert drops.rain_optical_depth(25.0, 29.5) == pytest.approx(29.5 * t1)
    n = drops.number_density_per_m3(25.0)
    assert t1 == pytest.approx(n * math.pi * drops.mean_squared_radius_m2(25.0))


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_rain_rate_is_a_settings_error(rate):
    with pytest.raises(SettingsError, match="rain-rate"):
        drops.number_density_per_m3(rate)


def test_bad_diameter_range_is_a_settings_error():
    with pytest.raises(SettingsError, match="diameter range"):
        drops.number_density_per_m3(10.0, 2.0, 1.0)
