"""Shared fixtures of the splash-model tests."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import pytest

# tools/build_presets.py (the preset targets) is imported by the tests as ``tools.…``.
_REPO = Path(__file__).resolve().parents[2]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

from compositor.splash import (  # noqa: E402
    SURFACE_KEYS,
    SURFACE_ORDERS,
    SplashMaterial,
    load_material,
    sample_splashes,
)
from compositor.splash.sampler import SAMPLER_BACKENDS  # noqa: E402


@pytest.fixture(scope="session")
def wood() -> SplashMaterial:
    return load_material("wood")


@pytest.fixture(scope="session")
def dense_material() -> SplashMaterial:
    """A valid material whose 54 coefficients are all non-zero (exercises every term)."""
    rng = np.random.default_rng(1234)
    base = {
        "mu_N": 10.0,
        "sigma_N": 4.0,
        "mu_v": 1500.0,
        "sigma_v": 400.0,
        "mu_theta": 40.0,
        "sigma_theta": 12.0,
        "shape_theta": -0.2,
    }
    coeffs = {}
    for key in SURFACE_KEYS:
        n = 6 if SURFACE_ORDERS[key] == 2 else 10
        # Term scales keep every term a few % of the constant over [0,50] x [0,180].
        scale = np.array(
            [
                1,
                1 / 50,
                1 / 180,
                1 / 9000,
                1 / 2500,
                1 / 32400,
                1 / 450000,
                1 / 1620000,
                1 / 125000,
                1 / 5832000,
            ]
        )[:n]
        c = base[key] * 0.05 * scale * rng.uniform(0.5, 1.0, n) * rng.choice([-1, 1], n)
        c[0] = base[key]
        coeffs[key] = c
    m = SplashMaterial("dense", "misc", coeffs, 2.0, 3.0, True, "test fixture: random terms")
    m.validate()
    return m


@pytest.fixture(params=SAMPLER_BACKENDS)
def sampler(request):
    """``sample_splashes`` with one backend: every sampler test runs on the compiled kernels
    and on the numpy reference."""
    return functools.partial(sample_splashes, backend=request.param)
