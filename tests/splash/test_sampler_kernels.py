"""The compiled sampler (numba) against the numpy reference, droplet by droplet.

Both backends derive every droplet's uniforms from the same counter-based stream
(compositor.splash._stream: the call's key and the droplet's index), redraws included, so
from one seed they give the same droplets: the same counts, events, drops and azimuths
exactly, and speeds, elevations, velocities and radii to the kernel's law-precision inline log
and exp (~1e-9 relative) and its sine and cosine against numpy's (measured differences: speeds
1e-9, elevations 3e-8 deg, radii 6e-10 relative). The laws
themselves are tested on both backends in test_splash_sampler.py and test_sampler_stream.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from compositor.splash import load_material, sample_splashes

# Tolerances: bounds that would hold even for a float32 transform (6e-8 unit roundoff): a
# Box-Muller factor off by <= ~1e-6 relative moves a speed mu + sigma z (|z| < 7) by
# <= 1e-6 x sigma x 7 / mu of itself: 2e-5 relative bounds it for sigma / mu < 3. The
# elevation loc + scale z is off by ~1e-6 x scale x |z| (scale ~ 10 deg, |z| < 20 in the GEV
# tail): 1e-3 deg absolute; a velocity component by the speed's relative error plus the
# elevation's (1e-3 deg = 2e-5 rad) times the speed. The kernel is float64 with ~1e-9
# law-precision log and exp (measured differences above), so these are loose bounds.
SPEED_RTOL = 2e-5
THETA_ATOL_DEG = 1e-3


def _both(material, alpha, seed, **kw):
    k = sample_splashes(material, alpha, np.random.default_rng(seed), backend="kernel", **kw)
    r = sample_splashes(material, alpha, np.random.default_rng(seed), backend="numpy", **kw)
    return k, r


def _assert_same_droplets(k, r):
    assert k.n_events == r.n_events and k.n_dropped == r.n_dropped
    np.testing.assert_array_equal(k.event, r.event)
    np.testing.assert_array_equal(k.droplet, r.droplet)
    np.testing.assert_array_equal(k.phi_deg, r.phi_deg)  # same float64 operations
    np.testing.assert_allclose(k.speed_m_s, r.speed_m_s, rtol=SPEED_RTOL)
    np.testing.assert_allclose(k.theta_deg, r.theta_deg, rtol=0, atol=THETA_ATOL_DEG)
    vel_atol = (SPEED_RTOL + np.radians(THETA_ATOL_DEG)) * r.speed_m_s[:, None]
    assert np.all(np.abs(k.velocity_m_s - r.velocity_m_s) <= vel_atol)
    assert np.all(np.abs(k.velocity_local_m_s - r.velocity_local_m_s) <= vel_atol)
    np.testing.assert_allclose(k.radius_m, r.radius_m, rtol=1e-5)  # exp(0.5 z): z's 1e-6 x 0.5 x 6


@pytest.mark.parametrize("name, alpha", [("wood", 0.0), ("wood", 30.0), ("glass", 45.0), ("plastic", 70.0)])
def test_kernel_draws_the_reference_droplets(name, alpha):
    k, r = _both(load_material(name), alpha, 5, n_events=400)
    assert k.n_droplets > 1000
    _assert_same_droplets(k, r)


@pytest.mark.parametrize("subbin_deg", [20.0, 1.0])
def test_kernel_draws_the_reference_droplets_at_any_subbin_width(subbin_deg):
    # The kernel's azimuth sine and cosine come from its sub-bin centre's by the addition
    # theorem, the offset up to half a sub-bin (10 deg at 20 deg sub-bins).
    k, r = _both(load_material("wood"), 30.0, 6, n_events=100, subbin_deg=subbin_deg)
    assert k.n_droplets > 10_000
    _assert_same_droplets(k, r)


def test_kernel_matches_with_mixed_inclinations_frames_and_drops():
    # Steep normals in the camera frame: many directions into the surface, redrawn and some
    # dropped (max_resample=1), several blocks of droplets, per-event drop radii.
    rng = np.random.default_rng(3)
    e = 900
    normal = rng.normal(size=(e, 3))
    normal[:, 1] = -np.abs(normal[:, 1]) - 0.2  # facing up (camera y is down)
    fall = np.tile([0.1, 1.0, 0.05], (e, 1))
    a0 = rng.uniform(0.5e-3, 2e-3, e)
    m = load_material("wood")
    k, r = _both(m, None, 9, normal=normal, fall_direction=fall, drop_radius_m=a0, max_resample=1)
    assert k.n_dropped > 100 and k.n_droplets > 40_000  # the drop path and more than one block
    _assert_same_droplets(k, r)


def test_kernel_comparison_catches_a_changed_draw():
    # Companion: the reference with its speeds 1e-4 off is outside the kernel's tolerance.
    k, r = _both(load_material("wood"), 30.0, 5, n_events=50)
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(k.speed_m_s, r.speed_m_s * (1 + 1e-4), rtol=SPEED_RTOL)


def test_the_kernel_is_cached_in_the_users_cache_folder(tmp_path):
    # NUMBA_CACHE_DIR defaults to $XDG_CACHE_HOME/rainify/numba; a second process reuses the
    # compiled kernel (no new index entries) instead of compiling it again.
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np; from compositor.splash import load_material, sample_splashes; "
        "sample_splashes(load_material('plastic'), 10.0, np.random.default_rng(0), n_events=5); "
        "from compositor import _numba; print(_numba.CACHE_DIR)"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    run = lambda: subprocess.run(  # noqa: E731
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert run() == str(tmp_path / "rainify" / "numba")
    cached = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert any(p.suffix == ".nbi" and "_sampler_kernels" in p.name for p in cached), cached
    stamps = {p: (tmp_path / p).stat().st_mtime_ns for p in cached}
    run()
    assert {p: (tmp_path / p).stat().st_mtime_ns for p in cached} == stamps
