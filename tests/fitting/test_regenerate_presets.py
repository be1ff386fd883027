"""tools/regenerate_presets.py: the shipped presets come out of the fitting pipeline."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

_REPO = Path(__file__).resolve().parents[2]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

from compositor.splash import SURFACE_KEYS, load_material  # noqa: E402
from tools.build_presets import TARGETS, target_material  # noqa: E402
from tools.regenerate_presets import regenerate  # noqa: E402


@pytest.fixture(scope="module")
def plastic():
    # Plastic: the fewest droplets of the Figure-12 materials, so the quickest to refit.
    return regenerate("plastic")


def test_published_constants_are_held_and_head_on_is_isotropic(plastic):
    m = plastic.material
    target = target_material("plastic")
    for key in TARGETS["plastic"].published:
        assert m.coefficients[key][0] == target.coefficients[key][0], key
        assert m.head_on()[key] == target.coefficients[key][0], key
    for key in SURFACE_KEYS:
        c = m.coefficients[key]
        pure_phi = [2, 5] + ([9] if c.size == 10 else [])
        assert np.all(c[pure_phi] == 0.0), key
    m.validate()
    assert set(m.fit_rms_percent) == set(SURFACE_KEYS)
    assert "fitted by tools/regenerate_presets.py" in m.provenance
    assert "20 splashes per inclination" in m.provenance  # EVENTS_PER_ALPHA, twice EGSR07's 10


#: How far a refit may move a fitted surface, as a fraction of the surface's largest |value| on
#: the measured grid (alpha in [0, 50] deg, phi in [0, 180] deg). The sector estimates come out
#: of Nelder-Mead fits (compositor.splash.fit) that stop once the simplex is below xatol = 1e-6
#: (counts: droplets, log sigma), 1e-7 (GEV) and 1e-8 (speeds); anywhere inside that ball is an
#: equally converged answer, and which point a run stops at depends on the last bits of the
#: likelihood's sums (numpy's SIMD/BLAS build). The surfaces are a linear least-squares map of
#: those estimates (a hat-matrix gain of a few on this grid), so 1e-5 of the surface's scale is
#: 10x the loosest optimizer tolerance, still three orders below the fit's own statistical noise
#: (RMS 3-6 %, EGSR07 §5.2), and 1e4x the 1.07e-9 a fresh numpy 2.4.6 / OpenBLAS install showed.
REFIT_SURFACE_RTOL = 1e-5


def _surface_mismatch(shipped, refit) -> dict[str, float]:
    """max |shipped - refit| / max |refit| over the measured grid, per surface."""
    from compositor.splash.fit import surface_grid_deg

    a, p = surface_grid_deg()
    out = {}
    for key in SURFACE_KEYS:
        ref = refit.evaluate_raw(key, a, p)
        out[key] = float(np.max(np.abs(shipped.evaluate_raw(key, a, p) - ref)) / np.max(np.abs(ref)))
    return out


def test_the_shipped_preset_is_what_the_script_writes(plastic):
    shipped = load_material("plastic")
    if "regenerate_presets" not in shipped.provenance:
        pytest.fail("presets/materials/plastic.toml was not written by tools/regenerate_presets.py")
    # The provenance carries the synthetic measurement's droplet count, its seed and the RMS
    # errors to 0.01 %: equal text means the same measurement went into the same fit.
    assert shipped.provenance == plastic.material.provenance
    # Held constants are copied, not fitted: bit-exact on any machine.
    for key in TARGETS["plastic"].published:
        assert shipped.coefficients[key][0] == plastic.material.coefficients[key][0], key
    mismatch = _surface_mismatch(shipped, plastic.material)
    assert max(mismatch.values()) <= REFIT_SURFACE_RTOL, mismatch


def test_the_shipped_preset_check_catches_a_changed_fit(plastic):
    # Companion: a refit whose mu_v moved by 1e-4 of its scale (a different measurement or
    # fit would move it by percent) fails the bound above.
    import dataclasses

    m = plastic.material
    coeffs = {k: np.array(v, float) for k, v in m.coefficients.items()}
    coeffs["mu_v"][1] += 1e-4 * abs(coeffs["mu_v"][0]) / 50.0  # alpha term: +1e-4 x mu_v(0) at 50 deg
    changed = dataclasses.replace(m, coefficients=coeffs)
    assert _surface_mismatch(changed, m)["mu_v"] > REFIT_SURFACE_RTOL
