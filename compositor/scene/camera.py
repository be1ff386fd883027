"""Pinhole camera: intrinsics and the world "up" direction (docs/design.md §3).

Camera frame is OpenCV's: x right, y down, z forward. Pixel centres are at integer
coordinates + 0.5 in the convention used throughout rainify: pixel (col, row) covers
[col, col+1) x [row, row+1) and its centre is (col + 0.5, row + 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SettingsError


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (continuous coordinates; the image centre is
        ``(width / 2, height / 2)``).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float = 60.0) -> Intrinsics:
        """Square pixels, principal point at the centre, horizontal field of view ``fov_deg``."""
        if not (0.0 < fov_deg < 180.0) or not math.isfinite(fov_deg):
            raise SettingsError(f"--fov must be between 0 and 180 degrees, got {fov_deg}")
        focal_px = 0.5 * width / math.tan(math.radians(fov_deg) / 2.0)
        return cls.from_focal(width, height, focal_px)

    @classmethod
    def from_focal(cls, width: int, height: int, focal_px: float) -> Intrinsics:
        """Square pixels with focal length ``focal_px``, principal point at the centre."""
        if not (focal_px > 0.0) or not math.isfinite(focal_px):
            raise SettingsError(f"--focal-px must be a positive number, got {focal_px}")
        return cls(int(width), int(height), float(focal_px), float(focal_px), width / 2.0, height / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 calibration matrix K (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def horizontal_fov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(0.5 * self.width / self.fx))

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera at another resolution."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    def project(self, points_cam_m: np.ndarray) -> np.ndarray:
        """Project camera-frame points to continuous pixel coordinates.

        Parameters
        ----------
        points_cam_m : (..., 3) ndarray
            Points in the camera frame [m]; z must be > 0.

        Returns
        -------
        (..., 2) ndarray
            ``(x_px, y_px)``.
        """
        p = np.asarray(points_cam_m, dtype=np.float64)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], axis=-1)

    def ray_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """The rays' x per column and y per row: shapes (W,) and (H,), float64.

        The ray through pixel (row, col) is ``(x[col], y[row], 1)``; :meth:`rays` is their grid.
        """
        cols = (np.arange(self.width) + 0.5 - self.cx) / self.fx
        rows = (np.arange(self.height) + 0.5 - self.cy) / self.fy
        return cols, rows

    def rays(self) -> np.ndarray:
        """Un-normalised rays K^-1 [x, y, 1] through every pixel centre, shape (H, W, 3)."""
        cols, rows = self.ray_axes()
        rays = np.empty((self.height, self.width, 3))
        rays[..., 0] = cols[None, :]
        rays[..., 1] = rows[:, None]
        rays[..., 2] = 1.0
        return rays


def up_from_pitch(pitch_deg: float) -> np.ndarray:
    """World up in camera coordinates for a camera pitched by ``pitch_deg`` (positive = looking down).

    A level camera has up = (0, -1, 0). Pitching the camera down by p rotates the world's
    up toward the camera's -z: up = (0, -cos p, -sin p).
    """
    if not math.isfinite(pitch_deg) or abs(pitch_deg) > 90.0:
        raise SettingsError(f"--pitch must be between -90 and 90 degrees, got {pitch_deg}")
    p = math.radians(pitch_deg)
    return np.array([0.0, -math.cos(p), -math.sin(p)])


def normalise_up(up: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Unit world-up vector from a user-given direction in the camera frame."""
    u = np.asarray(up, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(u))
    if not np.all(np.isfinite(u)) or n == 0.0:
        raise SettingsError(f"--up must be a non-zero finite vector X,Y,Z, got {tuple(u)}")
    return u / n
