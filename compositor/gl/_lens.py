"""Thin-lens defocus of drops and droplets (``--defocus``, issue 15 §4).

A thin lens of focal length f and aperture diameter A = f / N focused at distance z_f images a
point at depth z as a uniform disc, the circle of confusion, of diameter on the sensor

    c = A f |z - z_f| / (z (z_f - f)),

in pixels ``c_px = c W / sensor_width`` (``f`` itself is ``f_px sensor_width / W``). Back in
the drop's own z-plane the disc has radius ``R(z) = (z / f_px) (c_px / 2) = (A / 2) |z - z_f|
/ (z_f - f)``: near the lens about the aperture radius, zero at the focus.

A drop of radius r seen through the lens is the drop's disc convolved with that disc; it is
drawn as the disc of radius ``r + R(z)`` (the streak widened by the blur radius) with its weight
times ``(r / (r + R))^2``, so its energy ``w pi r_px^2`` is kept; the drawing rules after that
(minimum size, spreading) see a larger, fainter drop. R is taken at the depth of the drop's
mid-exposure position, which changes by centimetres over an exposure.

Assumptions, where they are made: the lens is focused beyond its focal length (z_f > f);
the convolved profile (a disc's image through a disc) is drawn as one uniform disc of the
summed radius, which is its support (its second moment is (r^2 + R^2) / 2 instead of
(r + R)^2 / 2: near the lens, where R >> r, the two agree).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SettingsError

#: Sensor width when none is given [mm]: the 36 mm "full frame" that focal lengths are quoted
#: for; with the default 60 deg field of view that is a 31 mm lens.
DEFAULT_SENSOR_WIDTH_MM: float = 36.0

#: Focus distance when none is given [m]: a street scene's subject distance; rain nearer than
#: about a metre is then visibly soft at f/2.8, as in footage shot with the lens wide open.
DEFAULT_FOCUS_M: float = 10.0

#: Aperture when none is given (f-number).
DEFAULT_F_NUMBER: float = 2.8


@dataclass(frozen=True)
class ThinLens:
    """A thin lens for one camera.

    Attributes
    ----------
    focal_length_m : float
        f [m].
    aperture_m : float
        Aperture diameter A = f / N [m].
    focus_m : float
        Focus distance z_f [m] (planar depth), > f.
    focal_px : float
        Focal length in pixels (horizontal), f_px.
    """

    focal_length_m: float
    aperture_m: float
    focus_m: float
    focal_px: float

    @classmethod
    def from_camera(
        cls,
        focal_px: float,
        width_px: int,
        focus_m: float = DEFAULT_FOCUS_M,
        f_number: float = DEFAULT_F_NUMBER,
        sensor_width_mm: float = DEFAULT_SENSOR_WIDTH_MM,
    ) -> ThinLens:
        """The lens of a camera of ``focal_px`` on a ``width_px`` image of a sensor this wide."""
        f_m = float(focal_px) * float(sensor_width_mm) * 1e-3 / float(width_px)
        if not float(focus_m) > f_m:
            raise SettingsError(
                f"--focus-m ({focus_m} m) must be beyond the lens's focal length ({1e3 * f_m:.1f} mm)"
            )
        return cls(f_m, f_m / float(f_number), float(focus_m), float(focal_px))

    def blur_radius_m(self, z_m: np.ndarray) -> np.ndarray:
        """R(z): the circle of confusion's radius in the z-plane [m], same shape as ``z_m``."""
        z = np.asarray(z_m, np.float64)
        return 0.5 * self.aperture_m * np.abs(z - self.focus_m) / (self.focus_m - self.focal_length_m)

    def coc_diameter_px(self, z_m: np.ndarray) -> np.ndarray:
        """c_px: the circle of confusion's diameter on the image [px]."""
        z = np.asarray(z_m, np.float64)
        with np.errstate(divide="ignore"):
            return 2.0 * self.focal_px * self.blur_radius_m(z) / z

    def defocused(self, radius_m: np.ndarray, weight: np.ndarray, z_m: np.ndarray):
        """(radius, weight) of drops drawn through the lens: r + R(z), w (r / (r + R))^2.

        Parameters
        ----------
        radius_m, weight, z_m : (N,) ndarray

        Returns
        -------
        (N,) float32, (N,) float32
        """
        r = np.asarray(radius_m, np.float64)
        blur = np.where(np.isfinite(z_m), self.blur_radius_m(np.nan_to_num(z_m, nan=self.focus_m)), 0.0)
        r_draw = r + blur
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r_draw > 0, np.square(r / np.where(r_draw > 0, r_draw, 1.0)), 1.0)
        return r_draw.astype(np.float32), (np.asarray(weight, np.float64) * scale).astype(np.float32)
