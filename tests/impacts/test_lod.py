"""Level of detail: the thinning rule keeps each splash's expected energy and the pass's total."""

from __future__ import annotations

import numpy as np
import pytest
from impacts_helpers import plane_geometry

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


def _with_and_without_lod(geometry, rain_rate_mm_h, seed, frames, measure, **settings):
    """Sum ``measure(sim, k) -> (energy, count, weights)`` over frames, level of detail off and on.

    Returns ({lod: energy}, {lod: count}, the weights with lod on, concatenated).
    """
    energy = {False: 0.0, True: 0.0}
    count = {False: 0, True: 0}
    weights = []
    for lod in (False, True):
        sim = SplashSimulator(
            geometry,
            rain_rate_mm_h,
            FPS,
            0.5 / FPS,
            seed=seed,
            export_particles=False,
            settings=SplashSettings(lod=lod, **settings),
        )
        for k in frames:
            e, n, w = measure(sim, k)
            energy[lod] += e
            count[lod] += n
            if lod:
                weights.append(w)
    return energy, count, np.concatenate(weights)


@pytest.fixture(scope="module")
def pass_energies():
    plastic = load_material("plastic")
    geometry, _ = plane_geometry(width=24, height=18, fov_deg=40.0, materials={0: plastic})

    def measure(sim, k):
        batch, table = sim.droplets_for_exposure(k)
        assert len(table) == 0  # export off
        return _energy(batch, geometry.intrinsics.fx), len(batch), batch.weight

    # 48 frames (about 4,800 splashes): the kept subset's energy then scatters by about 1 %
    # around the full pass's (sd 0.9 % over seeds 2-5; with 24 frames it was 1.1-1.6 %, and
    # issue 17's impact stream drew a -1.9 % there), so a 5 % error stands out of the 3 % tolerance.
    return _with_and_without_lod(
        geometry, 50.0, 2, range(2, 50), measure, max_droplet_age_s=0.02, lod_min_keep_fraction=0.5
    )


def test_level_of_detail_preserves_the_pass_energy(pass_energies):
    energy, count, weights = pass_energies
    assert count[True] < 0.6 * count[False]  # the pass got cheaper
    assert np.all((weights == 1.0) | (weights > 1.0)) and weights.max() <= 2.0 + 1e-6  # 1/p, p >= 0.5
    assert abs(energy[True] / energy[False] - 1.0) < 0.03, energy[True] / energy[False]


def test_pass_energy_check_fails_for_weights_off_by_5_percent(pass_energies):
    energy, _, _ = pass_energies
    assert abs(1.05 * energy[True] / energy[False] - 1.0) > 0.03


def _crown_energy(crowns, intr):
    """Sum over drawn crown triangles of frame opacity x projected area [px^2]."""
    v = crowns.vertices_cam_m.astype(np.float64)
    px = np.stack([intr.fx * v[..., 0] / v[..., 2], intr.fy * v[..., 1] / v[..., 2]], axis=-1)
    a, b, c = px[:, 0], px[:, 1], px[:, 2]
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    return float(np.sum(crowns.frame_opacity() * area))


@pytest.fixture(scope="module")
def crown_energies():
    from compositor.impacts._crowns import TRIANGLES_PER_CROWN

    metal = load_material("metal")
    assert metal.forms_corona
    geometry, _ = plane_geometry(width=240, height=180, fov_deg=10.0, far_m=9.0, materials={0: metal})

    def measure(sim, k):
        crowns = sim.crowns_for_exposure(k)
        n = crowns.n_triangles // TRIANGLES_PER_CROWN
        return _crown_energy(crowns, geometry.intrinsics), n, crowns.weight[::TRIANGLES_PER_CROWN]

    return _with_and_without_lod(geometry, 25.0, 6, range(2, 40), measure)


def test_crown_level_of_detail_preserves_the_crown_energy(crown_energies):
    energy, count, weights = crown_energies
    assert count[True] < 0.6 * count[False]  # fewer crowns drawn ...
    assert np.any(weights == 1.0) and np.any(weights > 1.0)  # ... some kept whole, some thinned
    assert abs(energy[True] / energy[False] - 1.0) < 0.05, energy[True] / energy[False]


def test_crown_energy_check_fails_for_weights_off_by_10_percent(crown_energies):
    energy, _, _ = crown_energies
    assert abs(1.1 * energy[True] / energy[False] - 1.0) > 0.05


def _rain_on(geometry, **settings):
    """A 50 mm/h splash simulator (seed 3, no particle export) with these splash settings."""
    return SplashSimulator(
        geometry, 50.0, FPS, 0.5 / FPS, seed=3, export_particles=False, settings=SplashSettings(**settings)
    )


def test_splash_budget_raises_the_threshold_and_keeps_the_energy():
    plastic = load_material("plastic")
    geometry, _ = plane_geometry(width=96, height=72, fov_deg=30.0, materials={0: plastic})
    base = dict(lod_min_keep_fraction=0.001)  # the budget must be reachable above the p_min floor
    free = _rain_on(geometry, **base)
    # 60 frames, and the budget rounded: ~9 kept / 3 sits at the 2|3 edge, and with 30 frames
    # the kept count's own Poisson noise (~10 %) and the 4 calibration frames' decided the test
    frames = range(10, 70)
    kept_free = [np.sum(free._event_weights(free.impacts_for_frame(k)) > 0) for k in frames]
    budget = max(1, round(np.mean(kept_free) / 3))
    n_impacts = np.mean([len(free.impacts_for_frame(k)) for k in frames])
    assert budget > 3 * 0.001 * n_impacts, (budget, n_impacts)
    capped = _rain_on(geometry, max_splashes_per_frame=budget, **base)
    assert free.lod_radius_px == SplashSettings().lod_min_radius_px
    assert capped.lod_radius_px > 1.5 * free.lod_radius_px
    imps = [capped.impacts_for_frame(k) for k in frames]
    w_capped = [capped._event_weights(i) for i in imps]
    w_free = [free._event_weights(i) for i in imps]
    kept = np.mean([np.sum(w > 0) for w in w_capped])
    assert abs(kept / budget - 1.0) < 0.2, (kept, budget)  # the budget is met on average
    # each splash's expected energy is unchanged: sum of weight x r^2 over events agrees
    r2 = [capped._mean_droplet_radius_px(i) ** 2 for i in imps]
    e_free = sum(np.sum(w * r) for w, r in zip(w_free, r2, strict=True))
    e_capped = sum(np.sum(w * r) for w, r in zip(w_capped, r2, strict=True))
    assert abs(e_capped / e_free - 1.0) < 0.1, e_capped / e_free
    # a budget the free threshold already meets changes nothing
    loose = _rain_on(geometry, max_splashes_per_frame=10**6, **base)
    assert loose.lod_radius_px == free.lod_radius_px


def test_splash_budget_below_the_keep_floor_lowers_the_floor():
    plastic = load_material("plastic")
    geometry, _ = plane_geometry(width=48, height=36, fov_deg=30.0, materials={0: plastic})
    frames = range(10, 60)
    free = _rain_on(geometry)
    n_impacts = np.mean([len(free.impacts_for_frame(k)) for k in frames])
    budget = max(1, int(0.004 * n_impacts))  # below the default floor's 0.01 x impacts
    capped = _rain_on(geometry, max_splashes_per_frame=budget)
    assert capped.lod_min_keep_fraction < SplashSettings().lod_min_keep_fraction
    kept = np.mean([np.sum(capped._event_weights(capped.impacts_for_frame(k)) > 0) for k in frames])
    assert kept <= 1.25 * budget, (kept, budget)
