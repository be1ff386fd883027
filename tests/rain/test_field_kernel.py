"""The drop field's compiled batch (compositor.rain._kernels.slab_streaks) against its numpy
reference (``DropField.batch(..., backend="numpy")``).

The kernel repeats the reference's arithmetic operation for operation; only the reference's
3x3 products go through BLAS, which may fuse or reorder their multiply-adds (a last-bit
difference of a float64 position, ~1e-15 of it). The outputs are float32, so the streaks are
expected bit for bit equal, and the tolerance below (2 float32 ulps of the position, 5e-7
relative) only keeps a fresh machine's BLAS from mattering; the selection (which drops are in
view), the layers, radii and weights are compared exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from compositor.rain.appearance import StreakAppearance
from compositor.rain.field import DropField
from compositor.scene.camera import Intrinsics, up_from_pitch

K = Intrinsics.from_fov(320, 180, 70.0)
FALL = np.array([0.0, 1.0, 0.0])


def _appearance(azimuths_deg) -> StreakAppearance:
    """What the batch reads of an appearance (its textures are not looked at)."""
    elevations = np.array([-80.0, -60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0, 80.0])
    n_layers = len(azimuths_deg) * elevations.size * 6
    return StreakAppearance(
        textures=np.zeros((n_layers, 2, 2, 3), np.float32),
        coverage=np.zeros((n_layers, 2, 2), np.float32),
        elevations_deg=elevations,
        n_phases=6,
        fall_dir_cam=FALL,
        exposure_s=1 / 48,
        diameter_mm=1.6,
        oscillation_period_s=0.031,
        azimuths_deg=np.asarray(azimuths_deg, float),
    )


def _field(wind=(0.0, 0.0, 0.0), pitch_deg=10.0) -> DropField:
    return DropField(
        K,
        up_from_pitch(pitch_deg),
        25.0,
        seed=11,
        wind_m_s=np.array(wind),
        near_m=0.3,
        far_m=40.0,
        max_drops=60_000,
    )


def _same(a, b, rtol=5e-7, atol=1e-9) -> bool:
    if len(a.layer) != len(b.layer):
        return False
    return (
        np.allclose(a.start_cam_m, b.start_cam_m, rtol=rtol, atol=atol)
        and np.allclose(a.end_cam_m, b.end_cam_m, rtol=rtol, atol=atol)
        and np.array_equal(a.layer, b.layer)
        and np.array_equal(a.radius_m, b.radius_m)
        and np.array_equal(a.weight, b.weight)
    )


@pytest.mark.parametrize(
    "wind, azimuths, pitch",
    [
        ((0.0, 0.0, 0.0), (-30.0, -15.0, 0.0, 15.0, 30.0), 10.0),
        ((3.0, 0.0, 1.0), (0.0,), -5.0),  # wind: every axis of the torus wraps
        ((0.0, 0.0, 0.0), None, 25.0),  # no appearance: layer 0
    ],
)
def test_compiled_batch_is_the_reference(wind, azimuths, pitch):
    field = _field(wind, pitch)
    app = None if azimuths is None else _appearance(azimuths)
    for t in (0.0, 1.0 / 24, 7.3, 600.0):  # 10 minutes in: drops wrapped many times
        ref = field.batch(t, 1 / 48, app, backend="numpy")
        got = field.batch(t, 1 / 48, app)
        assert len(ref.layer) > 1000  # a real selection, near drops and far
        assert _same(ref, got), t
        if app is not None:
            assert np.unique(got.layer).size > 2 * app.n_phases  # several elevations, every phase


def test_the_comparison_sees_a_5_percent_error():
    # companion: a batch whose exposure is 5 % longer moves every streak's end by 5 % of its
    # length, which the tolerance above cannot hide; so does a 5 % slower oscillation, which
    # moves the phases and with them the layers
    field = _field()
    app = _appearance((-30.0, 0.0, 30.0))
    ref = field.batch(1.0, 1 / 48, app, backend="numpy")
    assert not _same(ref, field.batch(1.0, 1.05 / 48, app))
    slow = _appearance((-30.0, 0.0, 30.0))
    object.__setattr__(slow, "oscillation_period_s", 1.05 * slow.oscillation_period_s)
    assert not _same(ref, field.batch(1.0, 1 / 48, slow))


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="backend"):
        _field().batch(0.0, 1 / 48, backend="gpu")
