"""Level of detail: the thinning rule keeps each splash's expected energy and the pass's total."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import plane_geometry

from compositor.impacts import SplashSettings, SplashSimulator, lod_keep_probability, lod_weights
from compositor.splash import load_material

FPS = 24.0


def test_keep_probability_rule():
    r = np.array([0.0, 0.01, 0.025, 0.05, 0.2, np.nan])
    p = lod_keep_probability(r, 0.05, 0.1)
    np.testing.assert_allclose(p, [0.1, 0.1, 0.25, 1.0, 1.0, 0.1])


def _thinned_energy_ratio(weight_scale):
    rng = np.random.default_rng(4)
    n = 200_000
    radius_px = rng.lognormal(np.log(0.02), 0.6, n)
    energy = np.pi * radius_px**2 * rng.poisson(20, n)  # a splash's on-screen energy
    w = lod_weights(radius_px, rng.random(n), 0.05, 0.05) * weight_scale
    assert 0.1 < np.mean(w > 0) < 0.4  # most splashes are thinned
    return np.sum(w * energy) / np.sum(energy)


def test_thinning_preserves_total_energy():
    assert abs(_thinned_energy_ratio(1.0) - 1.0) < 0.02


def test_energy_check_fails_when_weights_are_off_by_5_percent():
    assert abs(_thinned_energy_ratio(1.05) - 1.0) > 0.02


def _energy(batch, fx):
    """Sum over drawn droplets and sub-frames of weight x (projected radius)^2 [px^2]."""
    pos = batch.positions_cam_m.astype(np.float64)
    exists = np.all(np.isfinite(pos), axis=-1)
    r_px = fx * batch.radius_m[None, :] / np.where(exists, pos[..., 2], 1.0)
    return float(np.sum(np.where(exists, batch.weight[None, :] * r_px**2, 0.0)))


@pytest.fixture(scope="module")
def pass_energies():
    plastic = load_material("plastic")
    geometry, _ = plane_geometry(width=24, height=18, fov_deg=40.0, materials={0: plastic})
    base = dict(max_droplet_age_s=0.02, lod_min_keep_fraction=0.5)
    sims = {
        lod: SplashSimulator(
            geometry,
            50.0,
            FPS,
            0.5 / FPS,
            seed=2,
            export_particles=False,
            settings=SplashSettings(lod=lod, **base),
        )
        for lod in (False, True)
    }
    energy = {False: 0.0, True: 0.0}
    count = {False: 0, True: 0}
    weights = []
    for k in range(2, 8):
        for lod, sim in sims.items():
            batch, table = sim.droplets_for_exposure(k)
            assert len(table) == 0  # export off
            energy[lod] += _energy(batch, geometry.intrinsics.fx)
            count[lod] += len(batch)
            if lod:
                weights.append(batch.weight)
    return energy, count, np.concatenate(weights)


def test_level_of_detail_preserves_the_pass_energy(pass_energies):
    energy, count, weights = pass_energies
    assert count[True] < 0.6 * count[False]  # the pass got cheaper
    assert np.all((weights == 1.0) | (weights > 1.0)) and weights.max() <= 2.0 + 1e-6  # 1/p, p >= 0.5
    assert abs(energy[True] / energy[False] - 1.0) < 0.03, energy[True] / energy[False]


def test_pass_energy_check_fails_for_weights_off_by_5_percent(pass_energies):
    energy, _, _ = pass_energies
    assert abs(1.05 * energy[True] / energy[False] - 1.0) > 0.03
