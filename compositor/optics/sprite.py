"""The splash-droplet sprite: one transparent water sphere ray-traced under the environment.

EGSR07 §6.2: every splash droplet is "essentially a transparent sphere that acts like a lens
with a large field of view of about 165°", and all droplets see roughly the same environment,
so one ray-traced sphere serves as the sprite of every droplet. The sphere is seen
orthographically (a droplet is far smaller than its distance), along the camera ray toward it.
"""

from __future__ import annotations

import numpy as np

from .._constants import WATER_REFRACTIVE_INDEX
from ..errors import SettingsError
from .dielectric import Sphere, trace_dielectric
from .envmap import EnvironmentMap


def view_basis(view_dir_cam) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(forward, right, down)`` of an orthographic view along ``view_dir_cam``.

    ``right`` is the camera x made perpendicular to the view, ``down = forward x right``; for
    ``view_dir_cam = (0, 0, 1)`` these are the camera axes, so sprite rows run down the image
    and columns to the right, like the frame.
    """
    f = np.asarray(view_dir_cam, dtype=np.float64).reshape(3)
    norm = np.linalg.norm(f)
    if not np.isfinite(norm) or norm == 0:
        raise SettingsError(f"view direction must be a non-zero finite vector, got {tuple(f)}")
    f = f / norm
    x = np.array([1.0, 0.0, 0.0])
    right = x - (x @ f) * f
    if np.linalg.norm(right) < 1e-6:
        y = np.array([0.0, 1.0, 0.0])
        right = np.cross(y, f)
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    return f, right, down


def sphere_sprite(
    envmap: EnvironmentMap,
    view_dir_cam=(0.0, 0.0, 1.0),
    size_px: int = 32,
    *,
    supersample: int = 4,
    refractive_index: float = WATER_REFRACTIVE_INDEX,
    max_internal_bounces: int = 4,
) -> np.ndarray:
    """Ray-trace a water sphere lit by ``envmap``.

    Parameters
    ----------
    envmap : EnvironmentMap
        Scene lighting (camera-frame directions).
    view_dir_cam : (3,) array_like
        Direction from the camera to the droplet (camera frame); default straight ahead.
    size_px : int
        Sprite side; the sphere's silhouette is inscribed in it.
    supersample : int
        Sub-pixel rays per side.
    refractive_index : float
    max_internal_bounces : int
        See :func:`compositor.optics.dielectric.trace_dielectric`.

    Returns
    -------
    (size_px, size_px, 4) float32
        RGB: mean scene-linear radiance of the covered part of each pixel (straight, not
        premultiplied; 0 where nothing is covered). A: fraction of the pixel the disc covers.
        Row 0 is the top of the sprite (toward the camera's -y), column 0 its left.
    """
    size, ss = int(size_px), int(supersample)
    if size < 1 or ss < 1:
        raise SettingsError(f"sprite size and supersampling must be >= 1, got {size}, {ss}")
    forward, right, down = view_basis(view_dir_cam)
    m = size * ss
    c = (np.arange(m) + 0.5) / m * 2.0 - 1.0  # sub-pixel centres over [-1, 1]
    yy, xx = np.meshgrid(c, c, indexing="ij")
    origins = -3.0 * forward + xx.reshape(-1, 1) * right + yy.reshape(-1, 1) * down
    dirs = np.broadcast_to(forward, origins.shape).copy()
    radiance, hit = trace_dielectric(
        origins,
        dirs,
        Sphere(1.0),
        envmap.radiance,
        refractive_index=refractive_index,
        max_internal_bounces=max_internal_bounces,
    )
    rad = radiance.reshape(size, ss, size, ss, 3).sum(axis=(1, 3))
    cnt = hit.reshape(size, ss, size, ss).sum(axis=(1, 3)).astype(np.float64)
    out = np.zeros((size, size, 4), np.float32)
    covered = cnt > 0
    out[covered, :3] = rad[covered] / cnt[covered, None]
    out[..., 3] = cnt / (ss * ss)
    return out
