"""The compiled landing search and exposure pass (compositor.impacts._kernels) against the
numpy reference.

Same arithmetic in the same order, so the drawn droplets' float32 positions and every NaN
(unborn, landed, out of view, behind the surface in the last coarse step) are identical.
"""

from __future__ import annotations

import numpy as np
from impacts_helpers import patch_geometry

from compositor.impacts import SplashSettings, SplashSimulator, _ballistics, _exposure
from compositor.scene.geometry import build_scene_geometry
from compositor.splash import load_material

FPS = 24.0


def _pole_scene():
    """A tilted ground behind a pole 1 m from the camera: depth edges, out-of-view droplets."""
    ground, _ = patch_geometry(plane_tilt_deg=10.0, materials={})
    depth = ground.depth_m.copy()
    depth[:, 30:34] = 1.0
    labels = np.where(np.isfinite(depth), 0, -1).astype(np.int32)
    labels[:, 30:34] = -1
    return build_scene_geometry(
        depth, ground.intrinsics, ground.up_cam, labels=labels, materials={0: load_material("wood")}
    )


def _batches(monkeypatch, kernel: bool, frames):
    monkeypatch.setattr(_exposure, "_EXPOSURE_KERNEL", kernel)
    monkeypatch.setattr(_ballistics, "LANDING_KERNEL", kernel)
    sim = SplashSimulator(_pole_scene(), 50.0, FPS, 0.5 / FPS, seed=3, settings=SplashSettings())
    return [sim.droplets_for_exposure(k)[0] for k in frames]


def test_exposure_kernel_gives_the_reference_positions(monkeypatch):
    frames = (6, 7)
    kernel = _batches(monkeypatch, True, frames)
    reference = _batches(monkeypatch, False, frames)
    for k, r in zip(kernel, reference, strict=True):
        assert k.positions_cam_m.dtype == np.float32 and k.positions_cam_m.shape == r.positions_cam_m.shape
        finite = np.isfinite(r.positions_cam_m[..., 0])
        assert finite.sum() > 1000 and (~finite).sum() > 1000  # both kinds of sub-frame occur
        np.testing.assert_array_equal(k.positions_cam_m, r.positions_cam_m)  # NaN where NaN
        np.testing.assert_array_equal(k.radius_m, r.radius_m)
        np.testing.assert_array_equal(k.weight, r.weight)


def test_exposure_comparison_sees_a_changed_surface_test(monkeypatch):
    # Companion: without the last-step surface test the reference draws droplets behind the
    # ground that the kernel hides, so the comparison above would fail.
    kernel = _batches(monkeypatch, True, (6,))[0]
    monkeypatch.setattr(_exposure, "surface_relation", lambda p, g: (np.zeros(p.shape[:-1], bool), None))
    reference = _batches(monkeypatch, False, (6,))[0]
    assert not np.array_equal(kernel.positions_cam_m, reference.positions_cam_m, equal_nan=True)


def test_landing_kernel_gives_the_reference_landing_ages(monkeypatch):
    # Droplets leaving random surface points (and a few from behind the pole's edge) with
    # random velocities: landings on the ground, behind the pole, out of view, and at max age.
    geometry = _pole_scene()
    rng = np.random.default_rng(4)
    h, w = geometry.depth_m.shape
    rows, cols = rng.integers(0, h, 4000), rng.integers(0, w, 4000)
    pts = geometry.points_cam_m[rows, cols].astype(np.float64)
    nrm = geometry.normals_cam[rows, cols].astype(np.float64)
    ok = np.all(np.isfinite(pts), axis=1) & np.all(np.isfinite(nrm), axis=1)
    origin = pts[ok] + 1e-3 * nrm[ok]
    velocity = rng.normal(0.0, 1.5, origin.shape) + 1.5 * nrm[ok]
    ages = {}
    for kernel in (True, False):
        monkeypatch.setattr(_ballistics, "LANDING_KERNEL", kernel)
        ages[kernel] = _ballistics.landing_age_s(origin, velocity, geometry, 0.2)
    np.testing.assert_array_equal(ages[True], ages[False])
    assert 0.05 < np.mean(ages[False] < 0.2) < 0.999  # both landed and still-flying droplets
