"""Latitude-longitude environment maps and the direction convention rainify uses.

Convention (fixed here, used by every reader, estimator and ray tracer):

* rows run from world "up" (elevation +90°, row 0) to "down" (-90°, last row);
* columns run over azimuth; the centre column is the camera's forward direction
  projected onto the horizontal plane, and azimuth grows toward the camera's right,
  wrapping at the left/right edges (so the image reads like a panorama seen from the
  camera: what is straight ahead is in the middle, what is to the right is right of it).

The world frame is built from the camera frame (x right, y down, z forward) and the
world up ``u`` (camera coordinates): ``forward_h`` = z made horizontal, ``right_h`` = x
made horizontal. Elevation = asin(d·u), azimuth = atan2(d·right_h, d·forward_h).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SettingsError


def horizontal_basis(up_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(forward_h, right_h, up)`` unit vectors in camera coordinates."""
    up = np.asarray(up_cam, float)
    up = up / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    forward = z - (z @ up) * up
    if np.linalg.norm(forward) < 1e-6:  # camera looking straight up or down
        x = np.array([1.0, 0.0, 0.0])
        right = x - (x @ up) * up
        right /= np.linalg.norm(right)
        forward = np.cross(up, right)
    forward /= np.linalg.norm(forward)
    # with OpenCV axes (y down) and up = -y: forward x up = z x (-y) = +x, the camera's right
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return forward, right, up


@dataclass(frozen=True)
class EnvironmentMap:
    """A lat-long radiance map in scene-linear units.

    Attributes
    ----------
    latlong : (He, We, 3) float32
        Radiance; ``We == 2 He``.
    up_cam : (3,) float64
        World up in camera coordinates.
    """

    latlong: np.ndarray
    up_cam: np.ndarray

    def __post_init__(self):
        h, w = self.latlong.shape[:2]
        if self.latlong.ndim != 3 or self.latlong.shape[2] != 3 or w != 2 * h:
            raise SettingsError(
                f"an environment map must be a 2:1 lat-long RGB image, got shape {self.latlong.shape}"
            )

    def directions_to_uv(self, directions_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (column, row) in [0, We) x [0, He) of unit directions (..., 3)."""
        forward, right, up = horizontal_basis(self.up_cam)
        d = np.asarray(directions_cam, float)
        elevation = np.arcsin(np.clip(d @ up, -1.0, 1.0))
        azimuth = np.arctan2(d @ right, d @ forward)
        h, w = self.latlong.shape[:2]
        col = (azimuth / (2 * np.pi) + 0.5) * w
        row = (0.5 - elevation / np.pi) * h
        return col, row

    def uv_to_directions(self, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        """Unit directions (..., 3), camera frame, of continuous (column, row)."""
        forward, right, up = horizontal_basis(self.up_cam)
        h, w = self.latlong.shape[:2]
        azimuth = (np.asarray(col, float) / w - 0.5) * 2 * np.pi
        elevation = (0.5 - np.asarray(row, float) / h) * np.pi
        ce = np.cos(elevation)[..., None]
        return (
            ce * np.cos(azimuth)[..., None] * forward
            + ce * np.sin(azimuth)[..., None] * right
            + np.sin(elevation)[..., None] * up
        )

    def radiance(self, directions_cam: np.ndarray) -> np.ndarray:
        """Bilinear radiance (..., 3) seen along unit directions (..., 3)."""
        col, row = self.directions_to_uv(directions_cam)
        h, w = self.latlong.shape[:2]
        x = col - 0.5
        y = np.clip(row - 0.5, 0.0, h - 1.0)
        x0 = np.floor(x).astype(np.int64)
        y0 = np.floor(y).astype(np.int64)
        fx = (x - x0)[..., None]
        fy = (y - y0)[..., None]
        x0w, x1w = x0 % w, (x0 + 1) % w
        y1 = np.minimum(y0 + 1, h - 1)
        img = self.latlong
        top = img[y0, x0w] * (1 - fx) + img[y0, x1w] * fx
        bottom = img[y1, x0w] * (1 - fx) + img[y1, x1w] * fx
        return (top * (1 - fy) + bottom * fy).astype(np.float32)

    def solid_angle_weights(self) -> np.ndarray:
        """Solid angle [sr] of each texel, shape (He, We); sums to 4 pi."""
        h, w = self.latlong.shape[:2]
        rows = np.arange(h)
        # area of a latitude band: integral of cos(elevation) d elevation = difference of sines
        el0 = (0.5 - rows / h) * np.pi
        el1 = (0.5 - (rows + 1) / h) * np.pi
        band = np.sin(el0) - np.sin(el1)
        return np.repeat((band * 2 * np.pi / w)[:, None], w, axis=1)
