"""The shipped presets: coverage, provenance, the published constants, EGSR07's orderings."""

from __future__ import annotations

import statistics

import numpy as np
import pytest

from compositor.splash import SURFACE_KEYS, list_materials, load_material
from tools.build_presets import TARGETS, target_material

PAPER_NAMES = (
    "wood",
    "brick",
    "concrete",
    "rusted_iron",
    "marble",
    "glass",
    "plastic",
    "metal",
    "paper",
    "silk",
    "umbrella_cloth",
    "water",
    "moss",
    "mud",
    "leather",
)
EXTRA_NAMES = ("asphalt", "ceramic_tile", "granite", "car_paint", "cotton", "cardboard", "grass")

#: EGSR07 Fig. 12 head-on constants as docs/figure12.md reads them (plastic's mu_theta/shape swapped).
FIG12 = {
    "wood": {"mu_N": 17.02, "sigma_N": 6.08, "mu_v": 1715.7, "sigma_v": 409.0},
    "plastic": {
        "mu_N": 2.57,
        "sigma_N": 1.73,
        "mu_v": 1331.5,
        "mu_theta": 32.56,
        "sigma_theta": 11.44,
        "shape_theta": 0.05,
    },
    "paper": {
        "mu_N": 11.78,
        "sigma_N": 6.51,
        "mu_v": 1519.41,
        "sigma_v": 342.5,
        "mu_theta": 63.46,
        "sigma_theta": 22.7,
        "shape_theta": -0.609,
    },
    "mud": {"mu_N": 7.53, "sigma_N": 4.30, "mu_v": 1786.1, "sigma_v": 477.15, "mu_theta": 16.46},
}


@pytest.fixture(scope="module")
def presets():
    return {m.name: m for m in list_materials()}


def head(presets, name, key):
    return presets[name].head_on()[key]


def test_at_least_22_presets_including_the_papers_fifteen(presets):
    assert len(presets) >= 22
    for name in PAPER_NAMES + EXTRA_NAMES:
        assert name in presets, name


def test_every_preset_validates_and_says_where_it_comes_from(presets):
    for name, m in presets.items():
        m.validate(name)
        assert m.category in ("rough", "smooth", "non-rigid", "misc")
        assert "Reconstructed" in m.provenance  # never claims to be measured data
        assert "tools/build_presets.py" in m.provenance
        assert m.crown_height_mm > 0 and m.crown_radius_mm > 0


def test_every_target_has_a_fitted_preset_close_to_it(presets):
    """The shipped presets come from fitting synthetic measurements of the targets
    (tools/regenerate_presets.py; tests/fitting checks they are exactly what it writes):
    each stays near its target where the sampler puts most droplets (head-on and down-slope)."""
    assert set(TARGETS) == set(presets)
    for name in TARGETS:
        target, fitted = target_material(name), presets[name]
        assert "fitted" in fitted.provenance, name
        for key in ("mu_N", "mu_v"):
            for alpha, phi in ((0.0, 0.0), (30.0, 10.0)):
                t, f = target.evaluate(key, alpha, phi), fitted.evaluate(key, alpha, phi)
                assert f == pytest.approx(t, rel=0.25), (name, key, alpha, phi)


def test_figure12_head_on_constants_are_kept_exactly(presets):
    for name, values in FIG12.items():
        for key, value in values.items():
            assert presets[name].coefficients[key][0] == value, (name, key)
            assert presets[name].head_on()[key] == value, (name, key)


def test_wood_speed_trend_at_phi0_matches_the_published_reading(presets):
    # docs/figure12.md: wood mu_v at phi = 0, alpha = 50 deg evaluates to 4206 mm/s.
    assert presets["wood"].evaluate("mu_v", 50.0, 0.0) == pytest.approx(4206.0, rel=1e-3)


def test_head_on_isotropy_of_every_preset(presets):
    phi = np.linspace(-180, 180, 73)
    for m in presets.values():
        for key in SURFACE_KEYS:
            v = m.evaluate(key, 0.0, phi)
            assert np.ptp(v) == 0.0, (m.name, key)


def test_brick_has_the_most_droplets(presets):
    n = {k: head(presets, k, "mu_N") for k in presets}
    assert max(n, key=n.get) == "brick"


def test_brick_and_concrete_many_fast_droplets(presets):
    for rough in ("brick", "concrete"):
        for other in ("wood", "plastic", "metal", "glass", "marble"):
            assert head(presets, rough, "mu_N") > head(presets, other, "mu_N")
            assert head(presets, rough, "mu_v") > head(presets, other, "mu_v")


def test_metal_fewer_droplets_and_bouncier(presets):
    for other in ("paper", "brick"):
        assert head(presets, "metal", "mu_N") < head(presets, other, "mu_N")
        assert head(presets, "metal", "mu_theta") > head(presets, other, "mu_theta")


def test_plastic_very_few_flat(presets):
    rigid = [k for k, m in presets.items() if m.category in ("rough", "smooth") and k != "plastic"]
    for other in rigid:
        assert head(presets, "plastic", "mu_N") < head(presets, other, "mu_N"), other
    for other in ("metal", "brick"):
        assert head(presets, "plastic", "mu_theta") < head(presets, other, "mu_theta")


def test_silk_is_the_slowest(presets):
    v = {k: head(presets, k, "mu_v") for k in presets}
    assert min(v, key=v.get) == "silk"
    assert v["silk"] < v["metal"] and v["silk"] < v["paper"]


def test_umbrella_cloth_flatter_and_fewer(presets):
    for other in ("brick", "concrete"):
        assert head(presets, "umbrella_cloth", "mu_theta") < head(presets, other, "mu_theta")
        assert head(presets, "umbrella_cloth", "mu_N") < head(presets, other, "mu_N")


def test_non_rigid_fewer_and_slower_than_rigid_counterpart(presets):
    pairs = [(t.name, t.rigid_counterpart) for t in TARGETS.values() if t.rigid_counterpart]
    assert ("paper", "wood") in pairs and len(pairs) >= 4
    for soft, rigid in pairs:
        assert presets[soft].category == "non-rigid"
        assert presets[rigid].category in ("rough", "smooth")
        assert head(presets, soft, "mu_N") < head(presets, rigid, "mu_N"), soft
        assert head(presets, soft, "mu_v") < head(presets, rigid, "mu_v"), soft


def test_hydrophobic_bouncier_and_only_down_slope_at_large_inclination(presets):
    hydro = [t.name for t in TARGETS.values() if t.hydrophobic]
    assert hydro
    others = statistics.median(head(presets, k, "mu_theta") for k in presets if k not in hydro)
    for name in hydro:
        m = presets[name]
        assert head(presets, name, "mu_theta") > others
        assert m.evaluate("mu_N", 50.0, 180.0) < 0.1 * m.evaluate("mu_N", 50.0, 0.0)


@pytest.mark.parametrize("alpha", [10.0, 30.0, 50.0])
def test_inclination_more_faster_flatter_toward_phi0(presets, alpha):
    for m in presets.values():
        assert m.evaluate("mu_N", alpha, 0.0) > m.evaluate("mu_N", alpha, 180.0), m.name
        assert m.evaluate("mu_v", alpha, 0.0) > m.evaluate("mu_v", alpha, 180.0), m.name
        assert m.evaluate("mu_theta", alpha, 0.0) < m.evaluate("mu_theta", alpha, 180.0), m.name


def test_inclination_effect_grows_with_alpha(presets):
    for m in presets.values():
        for key in ("mu_N", "mu_v"):
            gaps = [m.evaluate(key, a, 0.0) - m.evaluate(key, a, 180.0) for a in (0, 10, 30, 50)]
            assert gaps[0] == 0.0 and np.all(np.diff(gaps) > 0), (m.name, key)


def test_speeds_rise_sharply_at_large_inclination(presets):
    for m in presets.values():
        if m.category in ("rough", "smooth"):
            # rising sharply: the rise from 30 to 50 deg exceeds that from 0 to 30 deg.
            v0, v30, v50 = (m.evaluate("mu_v", a, 0.0) for a in (0.0, 30.0, 50.0))
            assert v50 - v30 > v30 - v0 > 0, m.name


def test_loading_by_name_matches_list(presets):
    assert load_material("wood") == presets["wood"]
