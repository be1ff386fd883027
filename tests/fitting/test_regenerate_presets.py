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


def test_the_shipped_preset_is_what_the_script_writes(plastic):
    shipped = load_material("plastic")
    if "regenerate_presets" not in shipped.provenance:
        pytest.fail("presets/materials/plastic.toml was not written by tools/regenerate_presets.py")
    for key in SURFACE_KEYS:
        np.testing.assert_allclose(
            shipped.coefficients[key], plastic.material.coefficients[key], rtol=1e-9, atol=1e-12
        )
    assert shipped.provenance == plastic.material.provenance
