"""The deterministic drop field: counts, determinism, continuity, geometry, level of detail."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compositor.errors import SettingsError
from compositor.rain import drops
from compositor.rain.field import DropField
from compositor.scene.camera import Intrinsics, up_from_pitch

K = Intrinsics.from_fov(64, 48, 60.0)
LEVEL_UP = np.array([0.0, -1.0, 0.0])


def _in_view(field: DropField, p: np.ndarray) -> np.ndarray:
    """Centres inside the frustum between near and far."""
    z = p[:, 2]
    ok = (z >= field.near_m) & (z <= field.far_m)
    zz = np.where(ok, z, 1.0)
    x = K.fx * p[:, 0] / zz + K.cx
    y = K.fy * p[:, 1] / zz + K.cy
    return ok & (x >= 0) & (x < K.width) & (y >= 0) & (y < K.height)


def _count_z_score(expected_scale: float) -> float:
    """z-score of the un-thinned in-view count over 4 seeds against the MP integral."""
    counts, expected = 0.0, 0.0
    for seed in range(4):
        f = DropField(K, LEVEL_UP, 10.0, seed=seed, near_m=0.5, far_m=6.0, max_drops=10**7)
        assert np.all(f.slab_keep_fractions == 1.0)
        b = f.batch(0.37 * seed, 1 / 50)
        counts += float(np.sum(b.weight * _in_view(f, b.start_cam_m.astype(np.float64))))
        expected += f.expected_drops_in_view * expected_scale
    return (counts - expected) / math.sqrt(expected)


def test_count_in_view_matches_marshall_palmer_integral():
    # weights here are n V_box / N_gen = 1 up to the rounding of N_gen
    assert abs(_count_z_score(1.0)) < 4.0


def test_count_check_rejects_a_density_5_percent_off():
    assert abs(_count_z_score(1.05)) > 6.0


def test_expected_drops_in_view_is_density_times_frustum_volume():
    f = DropField(K, LEVEL_UP, 25.0, near_m=1.0, far_m=2.0, max_drops=10)
    vol = (K.width / K.fx) * (K.height / K.fy) * (2.0**3 - 1.0) / 3.0
    assert f.expected_drops_in_view == pytest.approx(drops.number_density_per_m3(25.0) * vol)


def _batch_arrays(b):
    return [b.start_cam_m, b.end_cam_m, b.radius_m, b.layer, b.weight]


def test_same_seed_and_time_give_the_same_batch_in_two_instances():
    kw = dict(seed=7, wind_m_s=(1.0, 0.0, 0.5), far_m=12.0, max_drops=5000)
    b1 = DropField(K, up_from_pitch(15.0), 25.0, **kw).batch(3.25, 1 / 48)
    b2 = DropField(K, up_from_pitch(15.0), 25.0, **kw).batch(3.25, 1 / 48)
    assert len(b1) > 100
    for a1, a2 in zip(_batch_arrays(b1), _batch_arrays(b2), strict=True):
        np.testing.assert_array_equal(a1, a2)
    b3 = DropField(K, up_from_pitch(15.0), 25.0, **{**kw, "seed": 8}).batch(3.25, 1 / 48)
    assert not np.array_equal(b1.start_cam_m[:50], b3.start_cam_m[:50])


def test_frame_k_alone_equals_frame_k_after_others():
    f = DropField(K, LEVEL_UP, 10.0, seed=1, far_m=10.0, max_drops=3000)
    alone = f.batch(10 / 24, 1 / 48)
    for k in range(10):
        f.batch(k / 24, 1 / 48)
    again = f.batch(10 / 24, 1 / 48)
    np.testing.assert_array_equal(alone.start_cam_m, again.start_cam_m)


@pytest.mark.parametrize(
    ("up", "wind"),
    [(LEVEL_UP, (0.0, 0.0, 0.0)), (up_from_pitch(35.0), (0.0, 0.0, 0.0)), (LEVEL_UP, (4.0, 0.0, 2.0))],
)
def test_drops_move_continuously_between_frames(up, wind):
    """A drop in view at frame k is at its position + v dt at frame k+1 (no wrap, no vanishing)."""
    f = DropField(K, up, 10.0, seed=3, wind_m_s=wind, far_m=15.0, max_drops=20_000)
    dt = 1 / 24
    p0, idx0 = f.positions_cam_m(5.0)
    p1, idx1 = f.positions_cam_m(5.0 + dt)
    np.testing.assert_array_equal(idx0, idx1)
    vel = np.concatenate([s.velocity_cam_m_s for s in f._slabs])
    seen = _in_view(f, p0)
    assert seen.sum() > 100
    np.testing.assert_allclose(p1[seen], p0[seen] + vel[seen] * dt, atol=1e-9)
    # and a drop in view at k+1 was at p - v dt at k (it did not jump in from elsewhere)
    seen1 = _in_view(f, p1)
    np.testing.assert_allclose(p0[seen1], p1[seen1] - vel[seen1] * dt, atol=1e-9)


def test_streak_length_is_speed_times_exposure_along_minus_up():
    f = DropField(K, LEVEL_UP, 10.0, seed=2, far_m=8.0, max_drops=2000)
    exposure = 1 / 60
    b = f.batch(1.0, exposure)
    seg = (b.end_cam_m - b.start_cam_m).astype(np.float64)
    v = drops.terminal_speed_m_s(2e3 * b.radius_m.astype(np.float64))
    np.testing.assert_allclose(np.linalg.norm(seg, axis=1), v * exposure, rtol=1e-5)
    np.testing.assert_allclose(
        seg / np.linalg.norm(seg, axis=1, keepdims=True), [[0, 1, 0]] * len(b), atol=1e-6
    )


def test_wind_tilts_the_streak_by_atan_w_over_v():
    wind = np.array([3.0, 0.0, 0.0])
    f = DropField(K, LEVEL_UP, 10.0, seed=2, wind_m_s=wind, far_m=8.0, max_drops=2000)
    b = f.batch(0.5, 1 / 50)
    seg = (b.end_cam_m - b.start_cam_m).astype(np.float64)
    v = drops.terminal_speed_m_s(2e3 * b.radius_m.astype(np.float64))
    tilt = np.arctan2(seg[:, 0], seg[:, 1])  # from the fall axis (+y, camera down) toward +x
    np.testing.assert_allclose(tilt, np.arctan(3.0 / v), atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(seg, axis=1), np.hypot(v, 3.0) / 50, rtol=1e-5)


def _coverage(field: DropField, z_wall_m: float, time_s: float, use_weight: bool = True) -> float:
    """Mean over the image of Σ w π r_px² of drops in front of a wall at ``z_wall_m``."""
    b = field.batch(time_s, 1 / 48)
    p = b.start_cam_m.astype(np.float64)
    sel = _in_view(field, p) & (p[:, 2] < z_wall_m)
    r_px = b.radius_m[sel] * K.fx / p[sel, 2]
    w = b.weight[sel] if use_weight else 1.0
    return float(np.sum(w * np.pi * r_px**2)) / (K.width * K.height)


def _coverage_stats(z_wall_m: float, use_weight: bool = True) -> tuple[float, float]:
    vals = []
    for seed in range(12):
        f = DropField(K, LEVEL_UP, 25.0, seed=seed, near_m=0.5, far_m=30.0, max_drops=3000)
        vals.append(_coverage(f, z_wall_m, 0.0, use_weight))
    return float(np.mean(vals)), float(np.std(vals, ddof=1) / math.sqrt(len(vals)))


def test_thinning_happens_and_keeps_the_budget():
    f = DropField(K, LEVEL_UP, 25.0, seed=0, near_m=0.5, far_m=30.0, max_drops=3000)
    assert f.expected_drops_in_view > 100_000
    keep = f.slab_keep_fractions
    assert keep[0] == 1.0 and keep[-1] < 0.05
    assert np.all(np.diff(keep) <= 1e-12)  # far slabs are thinned more
    b = f.batch(0.0, 1 / 48)
    assert len(b) < 3 * 3000


@pytest.mark.parametrize("z_wall_m", [1.0, 30.0])
def test_thinning_preserves_expected_coverage(z_wall_m):
    mean, se = _coverage_stats(z_wall_m)
    target = drops.rain_optical_depth(25.0, z_wall_m - 0.5)
    assert se < 0.06 * target
    assert abs(mean - target) < 4.0 * se


def test_coverage_check_detects_missing_lod_weights():
    mean, se = _coverage_stats(30.0, use_weight=False)
    assert abs(mean - drops.rain_optical_depth(25.0, 29.5)) > 4.0 * se


def test_far_wall_gets_several_times_the_coverage_of_a_near_wall():
    near, _ = _coverage_stats(1.0)
    far, _ = _coverage_stats(30.0)
    assert far > 10.0 * near


def test_layers_come_from_the_appearance():
    class Fake:
        n_phases = 4
        oscillation_period_s = 0.01

        def layer_for(self, dirs, phase):
            assert dirs.shape[1] == 3 and np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
            return (100 + phase).astype(np.int32)

    f = DropField(K, LEVEL_UP, 10.0, seed=2, far_m=8.0, max_drops=2000)
    b = f.batch(0.0, 1 / 48, Fake())
    assert set(np.unique(b.layer)) <= {100, 101, 102, 103} and len(np.unique(b.layer)) == 4
    assert np.all(f.batch(0.0, 1 / 48).layer == 0)


def test_bad_settings_raise():
    with pytest.raises(SettingsError, match="near"):
        DropField(K, LEVEL_UP, 10.0, near_m=5.0, far_m=1.0)
    with pytest.raises(SettingsError, match="wind"):
        DropField(K, LEVEL_UP, 10.0, wind_m_s=(float("nan"), 0, 0))
    with pytest.raises(SettingsError, match="exposure"):
        DropField(K, LEVEL_UP, 10.0, far_m=5.0, max_drops=100).batch(0.0, -1.0)


def test_oscillation_phase_advances_with_time():
    from scipy.spatial import cKDTree

    class Fake:
        n_phases = 8
        oscillation_period_s = 0.006

        def layer_for(self, dirs, phase):
            return phase.astype(np.int32)

    f = DropField(K, LEVEL_UP, 10.0, seed=5, far_m=8.0, max_drops=2000)
    step = Fake.oscillation_period_s / Fake.n_phases
    exposure = 1e-3
    a = f.batch(1.0, exposure, Fake())
    vel = (a.end_cam_m - a.start_cam_m).astype(np.float64) / exposure
    for dt, shift in ((step, 1), (Fake.oscillation_period_s, 0)):
        b = f.batch(1.0 + dt, exposure, Fake())
        predicted = a.start_cam_m + vel * dt
        dist, j = cKDTree(b.start_cam_m).query(predicted)
        match = dist < 1e-5  # the same drop, moved on (a few leave the view)
        assert match.mean() > 0.9
        np.testing.assert_array_equal((b.layer[j[match]] - a.layer[match]) % 8, shift)
