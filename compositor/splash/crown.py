"""Crown size of a corona splash scaled to the impacting drop (EGSR07 §3.3, docs/design.md §5).

A material stores its fully formed crown at the reference impact (a0 = 1 mm at
V_ref = 200 sqrt(a0) ≈ 6.32 m/s, EGSR07 §4.1-4.2). Other drops use the published scaling
laws as ratios to that reference:

* radius ``R ∝ (2 a0)^(1/4) V^(1/3)`` (Yarin 2006, quoted in EGSR07 §3.3);
* height ``H ∝ (2 a0 V^2)^(2/3)`` (Cossali et al. 2004, quoted in EGSR07 §3.3).

The generic crown mesh and its growth over its life live with the renderer's impact
stage (:mod:`compositor.impacts`).
"""

from __future__ import annotations

import numpy as np

from .._constants import REFERENCE_DROP_RADIUS_M, REFERENCE_IMPACT_SPEED_M_S
from ..errors import SettingsError
from .model import SplashMaterial


def crown_size_m(material: SplashMaterial, drop_radius_m, impact_speed_m_s) -> tuple[np.ndarray, np.ndarray]:
    """Height and radius of the fully formed crown for a given drop and impact speed.

    Parameters
    ----------
    material : SplashMaterial
        Supplies ``crown_height_mm`` and ``crown_radius_mm`` at the reference impact.
    drop_radius_m : float or array_like
        Radius a0 of the impacting drop [m] (> 0).
    impact_speed_m_s : float or array_like
        Impact speed V [m/s] (>= 0); broadcast against ``drop_radius_m``.

    Returns
    -------
    height_m, radius_m : ndarray
        Broadcast shape of the inputs [m]. A material with ``forms_corona = False`` still
        returns its sizes; whether to draw a crown is the caller's decision.
    """
    a0 = np.asarray(drop_radius_m, float)
    v = np.asarray(impact_speed_m_s, float)
    if np.any(~np.isfinite(a0)) or np.any(a0 <= 0):
        raise SettingsError("drop_radius_m must be finite and > 0")
    if np.any(~np.isfinite(v)) or np.any(v < 0):
        raise SettingsError("impact_speed_m_s must be finite and >= 0")
    a_ratio = a0 / REFERENCE_DROP_RADIUS_M
    v_ratio = v / REFERENCE_IMPACT_SPEED_M_S
    radius_ratio = a_ratio**0.25 * v_ratio ** (1.0 / 3.0)
    height_ratio = (a_ratio * v_ratio**2) ** (2.0 / 3.0)
    height_m = material.crown_height_mm * 1.0e-3 * height_ratio
    radius_m = material.crown_radius_mm * 1.0e-3 * radius_ratio
    return height_m, radius_m
