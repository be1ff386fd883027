"""The vectorised rain-impact sampler (issue 17): per-pixel allocation of the tile counts, the
keyed per-tile streams, and the drop-size quantile function."""

from __future__ import annotations

import numpy as np
import pytest
from impacts_helpers import plane_geometry
from scipy import stats

from compositor.impacts._impacts import (
    TILE_PX,
    RainImpactField,
    _flux_weighted_diameter_table,
    _flux_weighted_diameters_mm,
)
from compositor.rain.drops import diameter_cdf
from compositor.splash import load_material

FPS = 24.0


@pytest.fixture(scope="module")
def wood():
    return load_material("wood")


def _row_counts(field, frames):
    """Impacts per image row over ``frames`` frames, and the rows' expected counts."""
    h = field.rate_per_s.shape[0]
    observed = np.zeros(h)
    for k in range(frames):
        rows = np.floor(field.sample(k)["pixel_xy"][:, 1]).astype(int)
        observed += np.bincount(rows, minlength=h)
    expected = field.rate_per_s.sum(axis=1) * frames / FPS
    return observed, expected


def _chi2_p(observed, expected):
    """p-value of Pearson's chi-square over the rows with at least 5 expected impacts."""
    use = expected >= 5
    o, e = observed[use], expected[use] * observed[use].sum() / expected[use].sum()
    return stats.chi2.sf(np.sum((o - e) ** 2 / e), use.sum() - 1)


@pytest.fixture(scope="module")
def perspective_rows(wood):
    # a ground plane in perspective: the rate per pixel grows ~20x from the bottom row to the
    # far rows, across 3 x 2 tiles; 40 frames at 40 mm/h are ~10^5 impacts
    geometry, _ = plane_geometry(width=160, height=100, materials={0: wood})
    field = RainImpactField(geometry, 40.0, FPS, None, seed=3, splash_labels={0})
    return _row_counts(field, 40)


def test_impacts_per_image_row_follow_the_per_pixel_rate(perspective_rows):
    observed, expected = perspective_rows
    assert observed.sum() > 50_000
    assert _chi2_p(observed, expected) > 0.01


def test_row_check_fails_for_rates_off_by_5_percent_in_half_the_image(perspective_rows):
    observed, expected = perspective_rows
    h = expected.size
    for half in (slice(0, h // 2), slice(h // 2, h)):
        wrong = expected.copy()
        wrong[half] *= 1.05
        assert _chi2_p(observed, wrong) < 0.01


def test_a_tiles_impacts_do_not_depend_on_the_other_tiles(wood):
    geometry, _ = plane_geometry(width=160, height=100, materials={0: wood})
    labels = np.where(np.isfinite(geometry.depth_m), 0, -1)
    labels[:TILE_PX, :TILE_PX] = -1  # tile (0, 0) gets no rain in the second scene
    other, _ = plane_geometry(width=160, height=100, materials={0: wood}, labels=labels)
    a = RainImpactField(geometry, 20.0, FPS, None, seed=9, splash_labels={0}).sample(5)
    b = RainImpactField(other, 20.0, FPS, None, seed=9, splash_labels={0}).sample(5)
    outside = ~((a["pixel_xy"][:, 0] < TILE_PX) & (a["pixel_xy"][:, 1] < TILE_PX))
    assert outside.sum() > 100 and (~outside).sum() > 10
    for key in ("pixel_xy", "time_s", "drop_diameter_mm", "lod_uniform", "position_cam_m"):
        np.testing.assert_array_equal(a[key][outside], b[key])


@pytest.mark.parametrize("rain_rate", [0.1, 1.0, 25.0, 100.0, 300.0])
def test_drop_size_quantiles_invert_the_flux_weighted_cdf(rain_rate):
    # deterministic: every u (with both ends and the last float below 1) maps to D with
    # cdf(D) = u to 1e-14 (the solver stops at 16 ulp, ~3.6e-15, where diameter_cdf's own
    # rounding, ~5 ulp, makes further steps noise)
    table = _flux_weighted_diameter_table(rain_rate)
    u = np.concatenate([np.random.default_rng(1).random(100_000), [0.0, 1e-300, 0.5, 1.0 - 2.0**-53]])
    d = _flux_weighted_diameters_mm(u, rain_rate, table)
    assert np.all((d >= 0.5) & (d <= 6.0))
    np.testing.assert_allclose(diameter_cdf(d, rain_rate, flux_weighted=True), u, rtol=0, atol=1e-14)
