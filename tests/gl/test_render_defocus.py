"""Thin-lens defocus (issue 15 §4): a drop near the lens spreads its energy over the circle of
confusion, energy kept."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import constant_textures, streak_batch

from compositor.errors import SettingsError
from compositor.gl import Renderer
from compositor.gl._lens import ThinLens
from compositor.scene.camera import Intrinsics


@pytest.fixture(scope="module")
def lens_renderer(ctx, streak_raster):
    """320x180 at 60 deg (fx = 277 px); with a 36 mm sensor a 31 mm lens."""
    r = Renderer(Intrinsics.from_fov(320, 180, 60.0), ctx, streak_raster=streak_raster)
    r.set_streak_textures(constant_textures([1.0, 1.0, 1.0]))
    yield r
    r.release()


def _static_drop(k, z_m, radius_m):
    p = np.array([[0.013 * z_m, -0.007 * z_m, z_m]])  # near the centre, off the pixel grid
    return streak_batch(p, p, radius_m)


def _radius_of_energy(layer, k):
    """sqrt(2 <rho^2>) of the alpha distribution around its centroid [px]: the radius of a
    uniform disc with the same second moment."""
    a = layer[..., 3].astype(np.float64)
    rows, cols = np.mgrid[0 : k.height, 0 : k.width] + 0.5
    m = a.sum()
    cx, cy = (a * cols).sum() / m, (a * rows).sum() / m
    return float(np.sqrt(2.0 * (a * ((cols - cx) ** 2 + (rows - cy) ** 2)).sum() / m)), m


def test_a_drop_at_30_cm_spreads_over_the_thin_lens_circle_of_confusion(lens_renderer):
    """f/2.8 focused at 10 m: a drizzle drop's (r = 0.25 mm) energy spreads over the analytic
    CoC (radius c_px / 2 = f_px A |z - z_f| / (2 z (z_f - f)), 5.0 px here) within 10 %, energy
    kept (alpha sum = pi r_px^2, within 2 %: pixel-centre sampling of a 5 px disc)."""
    k = lens_renderer.intrinsics
    z, r = 0.3, 0.00025
    lens = ThinLens.from_camera(k.fx, k.width, focus_m=10.0, f_number=2.8, sensor_width_mm=36.0)
    f_m = k.fx * 0.036 / k.width
    coc_px = k.fx * (f_m / 2.8) * abs(z - 10.0) / (z * (10.0 - f_m))  # the textbook formula
    np.testing.assert_allclose(lens.coc_diameter_px(z), coc_px, rtol=1e-12)
    lens_renderer.set_lens(lens)
    try:
        blurred = lens_renderer.render_streaks(_static_drop(k, z, r)).copy()
    finally:
        lens_renderer.set_lens(None)
    sharp = lens_renderer.render_streaks(_static_drop(k, z, r)).copy()
    r_px = k.fx * r / z
    radius, energy = _radius_of_energy(blurred, k)
    # the drawn disc is r_px + c/2 (the drop's disc widened by the blur radius)
    assert abs(radius / (0.5 * coc_px) - 1.0) < 0.10
    assert abs(radius / (r_px + 0.5 * coc_px) - 1.0) < 0.10
    np.testing.assert_allclose(energy, np.pi * r_px**2, rtol=0.02)
    np.testing.assert_allclose(energy, blurred[..., 3].sum(dtype=np.float64), rtol=1e-12)
    # the check has teeth: the pinhole drop (no blur) is far from the CoC
    assert _radius_of_energy(sharp, k)[0] < 0.3 * 0.5 * coc_px


def test_a_drop_at_the_focus_distance_stays_sharp(lens_renderer):
    k = lens_renderer.intrinsics
    lens = ThinLens.from_camera(k.fx, k.width, focus_m=2.0, f_number=2.8)
    batch = _static_drop(k, 2.0, 0.03)  # 2 px radius
    lens_renderer.set_lens(lens)
    try:
        focused = lens_renderer.render_streaks(batch).copy()
    finally:
        lens_renderer.set_lens(None)
    np.testing.assert_array_equal(focused, lens_renderer.render_streaks(batch))


def test_lens_focused_inside_its_focal_length_is_refused():
    with pytest.raises(SettingsError, match="--focus-m"):
        ThinLens.from_camera(1000.0, 100, focus_m=0.2)  # a 360 mm lens
