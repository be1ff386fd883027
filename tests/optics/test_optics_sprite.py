"""The splash-droplet sphere sprite (EGSR07 §6.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compositor.errors import SettingsError
from compositor.optics import EnvironmentMap, sphere_sprite, view_basis

UP = np.array([0.0, -1.0, 0.0])


def _env(fn, h: int = 32) -> EnvironmentMap:
    lat = np.zeros((h, 2 * h, 3), np.float32)
    rows = (np.arange(h) + 0.5) / h
    elevation = (0.5 - rows) * np.pi
    lat[:] = fn(elevation)[:, None, None]
    return EnvironmentMap(lat, UP)


def test_white_environment_gives_white_disc_of_the_right_area():
    sprite = sphere_sprite(_env(lambda e: np.ones_like(e)), size_px=32)
    assert sprite.shape == (32, 32, 4) and sprite.dtype == np.float32
    a = sprite[..., 3]
    assert a.sum() == pytest.approx(math.pi * 16**2, rel=0.01)
    np.testing.assert_allclose(sprite[a > 0, :3], 1.0, rtol=1e-5)
    np.testing.assert_array_equal(sprite[a == 0, :3], 0.0)
    assert a[16, 16] == 1.0 and a[0, 0] == 0.0


def test_refraction_shows_the_sky_upside_down():
    """A drop is a wide-angle lens that inverts the scene (Garg & Nayar 2004): with a bright
    sky and a dark ground the bottom of the drop's centre is brighter than its top."""
    sprite = sphere_sprite(_env(lambda e: np.where(e > 0, 1.0, 0.05)), size_px=32)
    centre = sprite[4:28, 12:20, 0]
    top, bottom = centre[:12].mean(), centre[12:].mean()
    assert bottom > 3.0 * top


def test_sprite_of_a_rotated_view_turns_with_it():
    env = _env(lambda e: np.where(e > 0, 1.0, 0.05))
    ahead = sphere_sprite(env, (0.0, 0.0, 1.0), size_px=16)
    # looking straight down the drop sees the ground through itself: darker overall
    down = sphere_sprite(env, (0.0, 1.0, 1e-3), size_px=16)
    assert down[..., 0].mean() < ahead[..., 0].mean()


def test_view_basis_is_the_camera_frame_straight_ahead():
    f, r, d = view_basis((0.0, 0.0, 2.0))
    np.testing.assert_allclose(np.stack([r, d, f]), np.eye(3), atol=1e-12)
    f, r, d = view_basis((1.0, 0.0, 0.0))  # degenerate x: still orthonormal
    np.testing.assert_allclose(np.stack([r, d, f]) @ np.stack([r, d, f]).T, np.eye(3), atol=1e-12)


def test_bad_sprite_arguments_raise():
    env = _env(lambda e: np.ones_like(e))
    with pytest.raises(SettingsError):
        sphere_sprite(env, (0.0, 0.0, 0.0))
    with pytest.raises(SettingsError):
        sphere_sprite(env, size_px=0)
