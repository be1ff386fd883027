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


def _crown_batch(monkeypatch, kernel: bool, frame: int):
    from compositor.impacts import _crowns

    monkeypatch.setattr(_crowns, "_CROWN_KERNEL", kernel)
    flat, _ = patch_geometry(materials={0: load_material("wood")})
    sim = SplashSimulator(flat, 100.0, FPS, 0.5 / FPS, seed=5)
    return sim.crowns_for_exposure(frame)


def test_crown_kernel_gives_the_reference_sheets(monkeypatch):
    # The same triangles and opacities; float32 output of float64 arithmetic in another order
    # (the kernel sums per vertex, the reference per array), so equal to 2 float32 ulps.
    for frame in (3, 4, 5):
        k, r = _crown_batch(monkeypatch, True, frame), _crown_batch(monkeypatch, False, frame)
        assert k.n_triangles == r.n_triangles
        if not r.n_triangles:
            continue
        np.testing.assert_allclose(k.vertices_cam_m, r.vertices_cam_m, rtol=2.5e-7, atol=1e-9)
        np.testing.assert_allclose(k.opacity, r.opacity, rtol=1e-6, atol=1e-7)
        assert 0.0 < float(r.opacity.mean()) < 0.5  # see-through sheets, some bright flanks
        break
    else:
        raise AssertionError("no crowns in frames 3-5")


def test_crown_kernel_moved_by_a_camera_transform(monkeypatch):
    """Through a sub-frame camera transform (a moving camera), kernel and reference agree, and
    the transform changes what they give (so the comparison would see it ignored)."""
    from compositor.impacts import _crowns

    rng = np.random.default_rng(1)
    c_n = 40
    centre = rng.normal(0.0, 0.5, (c_n, 3)) + [0.0, 1.0, 5.0]
    normal = np.tile([0.0, -1.0, 0.0], (c_n, 1)) + rng.normal(0, 0.05, (c_n, 3))
    axis_x = _crowns.perpendicular_unit(
        normal / np.linalg.norm(normal, axis=1)[:, None], np.array([1.0, 0, 0])
    )
    height, radius = rng.uniform(1e-3, 4e-3, c_n), rng.uniform(2e-3, 6e-3, c_n)
    sub = rng.integers(0, 4, c_n)
    transforms = np.tile(np.eye(4), (4, 1, 1))
    for s in range(4):
        a = 0.1 * (s + 1)
        transforms[s, :3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
        transforms[s, :3, 3] = [0.2 * s, -0.1, 0.3]
    args = (centre, normal, axis_x, height, radius, sub)
    kv, ko = _crowns._compiled_crown_sheets(*args, transforms)
    rv, ro = _crowns.crown_sheets_numpy(*args, transforms)
    np.testing.assert_allclose(kv, rv, rtol=2.5e-7, atol=1e-9)
    np.testing.assert_allclose(ko, ro, rtol=1e-6, atol=1e-7)
    sv, _ = _crowns.crown_sheets_numpy(*args, None)
    assert np.abs(sv - rv).max() > 0.1
