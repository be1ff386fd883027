"""Fitting (EGSR07 §5.2): 1-D estimators, surfaces, and the round trip model → rows → fit."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from scipy import stats

from compositor.splash import SURFACE_KEYS, SURFACE_ORDERS, SplashMaterial, load_material
from compositor.splash import fit as F
from compositor.splash._polynomial import design_matrix
from compositor.splash.rig import sample_rows
from compositor.splash.sampler import sample_splashes

ALPHAS = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)

#: The round-trip bounds of the issue: relative RMS over [0, 50] x [0, 180] deg, and the GEV
#: shape factor in absolute terms.
ROUND_TRIP_REL_RMS_PERCENT = 6.0
ROUND_TRIP_SHAPE_ABS = 0.05


def surface_errors(fitted: SplashMaterial, reference: SplashMaterial) -> dict[str, float]:
    """Relative RMS [%] of each surface (absolute RMS for the shape) on the 1° grid."""
    a, p = F.surface_grid_deg()
    out = {}
    for key in SURFACE_KEYS:
        f = fitted.evaluate_raw(key, a, p)
        r = reference.evaluate_raw(key, a, p)
        out[key] = (
            float(np.sqrt(np.mean((f - r) ** 2))) if key == "shape_theta" else F.relative_rms_percent(f, r)
        )
    return out


def within_round_trip_bounds(errors: dict[str, float]) -> bool:
    return all(
        errors[k] <= (ROUND_TRIP_SHAPE_ABS if k == "shape_theta" else ROUND_TRIP_REL_RMS_PERCENT)
        for k in SURFACE_KEYS
    )


@pytest.fixture(scope="module")
def wood() -> SplashMaterial:
    return load_material("wood")


@pytest.fixture(scope="module")
def wood_fit(wood):
    rows = sample_rows(wood, ALPHAS, 50, np.random.default_rng(20070625))
    return F.fit_material(rows, "wood_fit", "rough")


# ---------------------------------------------------------------------- constants in sync
def test_surface_keys_and_orders_match_the_model():
    assert F._SURFACE_KEYS == SURFACE_KEYS
    assert F._SURFACE_ORDERS == SURFACE_ORDERS


# ---------------------------------------------------------------------- 1-D estimators
GEV_TRUE = (40.0, 10.0, -0.2)  # loc [deg], scale [deg], shape


def gev_sample(loc, scale, shape, n, seed):
    return stats.genextreme.rvs(
        -shape, loc=loc, scale=scale, size=n, random_state=np.random.default_rng(seed)
    )


#: Recovery tolerances for 50 000 samples: about 2.5-5 standard errors of the
#: maximum-likelihood estimates (loc ±0.06°, scale ±0.4 %, shape ±0.0035 at this size), and
#: below the 5 % offsets of the companion test (2°, 5 %, 0.01).
GEV_N = 50_000
GEV_TOL = (0.3, 0.015, 0.005)


def gev_recovered(fitted, truth, tol=GEV_TOL) -> bool:
    loc, scale, shape = fitted
    return (
        abs(loc - truth[0]) < tol[0]
        and abs(scale / truth[1] - 1.0) < tol[1]
        and abs(shape - truth[2]) < tol[2]
    )


@pytest.fixture(scope="module")
def gev_data():
    x = gev_sample(*GEV_TRUE, GEV_N, 1)
    return x, F.fit_gev(x)


def test_gev_fit_recovers_its_three_parameters(gev_data):
    x, fitted = gev_data
    assert gev_recovered(fitted, GEV_TRUE), fitted
    # ... and the fitted distribution passes a KS test on the data it came from.
    dist = stats.genextreme(-fitted[2], loc=fitted[0], scale=fitted[1])
    assert stats.kstest(x, dist.cdf).pvalue > 0.05


@pytest.mark.parametrize("index", [0, 1, 2])
def test_gev_recovery_check_fails_for_a_parameter_off_by_5_percent(gev_data, index):
    x, fitted = gev_data
    off = list(GEV_TRUE)
    off[index] *= 1.05
    assert not gev_recovered(fitted, off)
    # A 5 % wrong location or scale is also visible to the KS test of the data (a 5 %
    # wrong shape, 0.01, is not: the likelihood fit is the sharper check there).
    if index in (0, 1):
        dist = stats.genextreme(-off[2], loc=off[0], scale=off[1])
        assert stats.kstest(x, dist.cdf).pvalue < 0.01


def test_truncated_gev_fit_recovers_the_untruncated_parameters():
    # An up-slope sector at alpha = 30 deg: elevations below atan(tan 30° cos φ) cannot leave.
    rng = np.random.default_rng(7)
    phi = rng.uniform(160.0, 180.0, 20000)
    theta = gev_sample(*GEV_TRUE, 20000, 8)
    bound = F.elevation_lower_bound_deg(30.0, phi)
    keep = theta > bound
    assert 0.05 < 1 - keep.mean() < 0.3
    plain = F.fit_gev(theta[keep])
    aware = F.fit_gev(theta[keep], bound[keep])
    tol = (0.5, 0.03, 0.02)  # ~2.5 standard errors at this sample size and truncation
    assert gev_recovered(aware, GEV_TRUE, tol), aware
    assert not gev_recovered(plain, GEV_TRUE, tol), plain


def test_rounded_gaussian_count_fit_undoes_the_clipping():
    rng = np.random.default_rng(3)
    mu, sigma = 2.57, 1.73  # plastic head-on (EGSR07 Fig. 12): 7 % of draws clip at 0
    counts = np.clip(np.rint(mu + sigma * rng.standard_normal(20000)), 0, None)
    m, s = F.fit_rounded_gaussian(counts)
    assert m == pytest.approx(mu, rel=0.02) and s == pytest.approx(sigma, rel=0.02)
    # The sample moments of the clipped counts are off by more than that.
    assert abs(counts.mean() / mu - 1) > 0.03 or abs(counts.std() / sigma - 1) > 0.03
    # Off by 5 %: the same check fails.
    assert not (m == pytest.approx(1.05 * mu, rel=0.02))


def test_positive_gaussian_speed_fit_undoes_the_truncation():
    rng = np.random.default_rng(4)
    mu, sigma = 1000.0, 700.0
    v = mu + sigma * rng.standard_normal(60000)
    v = v[v > 0]
    m, s = F.fit_positive_gaussian(v)
    assert m == pytest.approx(mu, rel=0.02) and s == pytest.approx(sigma, rel=0.02)
    assert abs(v.std() / sigma - 1) > 0.05


# ---------------------------------------------------------------------- surfaces
def test_surface_fit_recovers_every_cubic_term_exactly():
    rng = np.random.default_rng(5)
    coeffs = np.array([1500.0, -40.0, 3.0, -0.5, 3.4, 0.01, -0.01, 0.002, -0.03, -1e-5])
    a, p = np.meshgrid(ALPHAS, np.arange(10.0, 180.0, 20.0), indexing="ij")
    y = design_matrix(a, p, 3) @ coeffs
    got = F.fit_surface(a.ravel(), p.ravel(), y.ravel(), 3, rng.uniform(0.5, 2.0, a.size))
    np.testing.assert_allclose(got, coeffs, rtol=1e-7, atol=1e-12)


def test_surface_fit_constraints():
    coeffs = np.array([17.0, 0.3, 0.0, -0.002, 0.001, 0.0])
    a, p = np.meshgrid(ALPHAS, np.arange(10.0, 180.0, 20.0), indexing="ij")
    y = design_matrix(a, p, 2) @ coeffs + 0.3 * np.random.default_rng(6).standard_normal(a.shape)
    got = F.fit_surface(a.ravel(), p.ravel(), y.ravel(), 2, fixed_constant=17.02, isotropic_head_on=True)
    assert got[0] == 17.02 and got[2] == 0.0 and got[5] == 0.0
    got = F.fit_surface(a.ravel(), p.ravel(), y.ravel(), 2, fixed_points=[(50.0, 0.0, 40.0)])
    assert design_matrix(50.0, 0.0, 2) @ got == pytest.approx(40.0, rel=1e-9)
    # Positivity: a surface forced through a negative corner is held above the floor.
    y2 = y.copy()
    y2[-1, -1] = -30.0
    got = F.fit_surface(a.ravel(), p.ravel(), y2.ravel(), 2, positive_floor=0.5)
    ga, gp = F.surface_grid_deg()
    assert np.min(design_matrix(ga, gp, 2) @ got) >= 0.5 - 1e-9


def test_head_on_data_alone_fits_only_phi_terms():
    a = np.zeros(9)
    p = np.arange(10.0, 180.0, 20.0)
    got = F.fit_surface(a, p, 5.0 + 0.01 * p, 2)
    np.testing.assert_allclose(got, [5.0, 0.0, 0.01, 0.0, 0.0, 0.0], atol=1e-10)


# ---------------------------------------------------------------------- round trip
def test_round_trip_through_rows_recovers_every_surface(wood, wood_fit):
    errors = surface_errors(wood_fit.material, wood)
    assert within_round_trip_bounds(errors), errors
    wood_fit.material.validate()
    assert set(wood_fit.material.fit_rms_percent) == set(SURFACE_KEYS)


@pytest.mark.parametrize("key", SURFACE_KEYS)
def test_round_trip_check_is_clearly_worse_for_a_perturbed_surface(wood, wood_fit, key):
    coeffs = {k: np.array(v) for k, v in wood.coefficients.items()}
    if key == "shape_theta":
        coeffs[key][0] += 0.1
    else:
        coeffs[key] = coeffs[key] * 1.10
    perturbed = wood.renamed("perturbed", coefficients=coeffs)
    good = surface_errors(wood_fit.material, wood)[key]
    bad = surface_errors(wood_fit.material, perturbed)[key]
    limit = ROUND_TRIP_SHAPE_ABS if key == "shape_theta" else ROUND_TRIP_REL_RMS_PERCENT
    assert bad > limit and bad > 2.0 * good, (key, good, bad)


def test_fit_reports_left_out_sectors(wood_fit):
    # Up-slope sectors at 50 deg lose most of their low elevations to the surface.
    assert any("alpha=50" in reason for reason in wood_fit.table.excluded["mu_theta"])
    text = "\n".join(wood_fit.summary_lines())
    assert "left out" in text and "RMS" in text


def test_sparse_sectors_are_left_out_of_speed_and_elevation_fits():
    rows = F.MeasurementRows.from_arrays(
        event=[0, 0, 1, 1, 1, 2],
        alpha_deg=[0.0] * 6,
        phi_deg=[5.0, 6.0, 7.0, 8.0, 100.0, 101.0],
        theta_deg=[30.0, 31.0, 32.0, 33.0, 34.0, 35.0],
        speed_m_s=[1.0, 1.1, 1.2, 1.3, 1.4, 1.5],
    )
    table = F.sector_statistics(rows)
    assert np.isfinite(table.values["mu_N"]).all()  # counts: zeros are data
    assert np.isnan(table.values["mu_v"][5])  # phi=100..120: 2 droplets
    assert np.isfinite(table.values["mu_N"][5])
    assert np.isnan(table.values["mu_theta"]).all()
    assert len(table.excluded["mu_theta"]) == 9


def test_rows_csv_round_trip_keeps_empty_events(tmp_path):
    rows = F.MeasurementRows.from_arrays(
        event=[0, 0, 2],
        alpha_deg=[10.0] * 3,
        phi_deg=[10.0, 20.0, 170.0],
        theta_deg=[30.0, 40.0, 50.0],
        speed_m_s=[1.0, 2.0, 3.0],
        event_alpha_deg={0: 10.0, 1: 10.0, 2: 10.0},
    )
    path = F.write_rows_csv(tmp_path / "rows.csv", rows)
    back = F.read_rows_csv(path)
    assert back.n_events == 3 and back.n_droplets == 3
    np.testing.assert_allclose(back.speed_m_s, rows.speed_m_s)
    joined = F.concat_rows([back, back])
    assert joined.n_events == 6 and len(set(joined.event.tolist())) == 4


def test_sampler_drop_correction_recovers_the_counts_of_a_flat_material():
    # Mud's elevations are low (μθ = 16.46°, EGSR07 Fig. 12): on an inclined sample most
    # up-slope draws point into the surface and the sampler drops them after its redraws.
    mud = load_material("mud")
    rows = sample_rows(mud, ALPHAS, 50, np.random.default_rng(20070625))
    plain = F.fit_material(rows, "mud_plain", "misc")
    redraws = inspect.signature(sample_splashes).parameters["max_resample"].default
    corrected = F.fit_material(rows, "mud_fit", "misc", sampler_max_resample=redraws)
    assert surface_errors(plain.material, mud)["mu_N"] > ROUND_TRIP_REL_RMS_PERCENT
    errors = surface_errors(corrected.material, mud)
    assert errors["mu_N"] < ROUND_TRIP_REL_RMS_PERCENT and errors["sigma_N"] < ROUND_TRIP_REL_RMS_PERCENT
    assert any("keeps only" in r for r in corrected.table.excluded["mu_N"])
