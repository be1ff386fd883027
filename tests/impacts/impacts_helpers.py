"""Synthetic scenes for the impacts tests: planes seen by a pinhole camera."""

from __future__ import annotations

import numpy as np

from compositor.scene.camera import Intrinsics, up_from_pitch
from compositor.scene.geometry import build_scene_geometry
from compositor.splash.model import SURFACE_KEYS, SURFACE_ORDERS, SplashMaterial

_TERMS = {2: 6, 3: 10}


def simple_material(
    name: str,
    mu_n: float,
    sigma_n: float,
    *,
    mu_v_mm_s: float = 1500.0,
    sigma_v_mm_s: float = 300.0,
    mu_theta_deg: float = 30.0,
    sigma_theta_deg: float = 8.0,
    shape_theta: float = 0.0,
    forms_corona: bool = False,
    slope_n_per_deg: float = 0.0,
) -> SplashMaterial:
    """A material with constant surfaces (isotropic at every alpha unless ``slope_n_per_deg``).

    ``slope_n_per_deg`` adds ``-slope * alpha * phi`` to mu_N (phi in degrees, folded to [0, 180]):
    more droplets toward phi = 0 (down-slope) the more inclined the impact, as EGSR07 §3.3 states.
    """
    constants = {
        "mu_N": mu_n,
        "sigma_N": sigma_n,
        "mu_v": mu_v_mm_s,
        "sigma_v": sigma_v_mm_s,
        "mu_theta": mu_theta_deg,
        "sigma_theta": sigma_theta_deg,
        "shape_theta": shape_theta,
    }
    coeffs = {}
    for key in SURFACE_KEYS:
        c = [0.0] * _TERMS[SURFACE_ORDERS[key]]
        c[0] = constants[key]
        if key == "mu_N":
            c[3] = -slope_n_per_deg
        coeffs[key] = c
    return SplashMaterial(
        name=name,
        category="rough",
        coefficients=coeffs,
        crown_height_mm=6.0,
        crown_radius_mm=5.0,
        forms_corona=forms_corona,
        provenance="test material with constant surfaces",
    )


def plane_geometry(
    *,
    width: int = 64,
    height: int = 48,
    fov_deg: float = 60.0,
    pitch_deg: float = 35.0,
    camera_height_m: float = 1.5,
    plane_tilt_deg: float = 0.0,
    labels=None,
    materials=None,
    surface_velocity=None,
    far_m: float = 12.0,
    tilt_about: str = "x",
):
    """A plane under a camera pitched down by ``pitch_deg``.

    The plane passes ``camera_height_m`` below the camera; its normal is world up tilted by
    ``plane_tilt_deg`` about the camera's x axis (``tilt_about="x"``; positive: the plane rises away
    from the camera, its down-slope points toward the camera) or about the horizontal forward
    axis (``tilt_about="forward"``; positive: down-slope points to the image's right).
    """
    intr = Intrinsics.from_fov(width, height, fov_deg)
    up = up_from_pitch(pitch_deg)
    t = np.radians(plane_tilt_deg)
    # rotate up about the camera x axis, toward the camera (-z)
    if tilt_about == "x":
        axis = np.array([1.0, 0.0, 0.0])
    else:
        axis = np.array([0.0, 0.0, 1.0]) - up[2] * up
        axis = axis / np.linalg.norm(axis)
    # Rodrigues rotation of up about the axis
    normal = up * np.cos(t) + np.cross(axis, up) * np.sin(t) + axis * np.dot(axis, up) * (1 - np.cos(t))
    rays = intr.rays()
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = -camera_height_m / denom
    depth = np.where((denom < 0) & (depth > 0) & (depth < far_m), depth, np.nan).astype(np.float32)
    if labels is None:
        labels = np.where(np.isfinite(depth), 0, -1)
    return build_scene_geometry(
        depth, intr, up, labels=labels, materials=materials or {}, surface_velocity_m_s=surface_velocity
    ), normal


def patch_geometry(**kwargs):
    """A narrow view (10° field of view) of about 0.3 m^2 of the plane: few impacts per frame."""
    kwargs.setdefault("fov_deg", 10.0)
    kwargs.setdefault("pitch_deg", 40.0)
    return plane_geometry(**kwargs)
