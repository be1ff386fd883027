"""rain stage: GN06 rain drops, their deterministic field and their streak appearance.

Public surface (docs/design.md §7): drop sizes and speeds (:mod:`.drops`), the wrapping drop field
(:class:`DropField`), and the ray-traced oscillating-drop streak database
(:func:`build_streak_appearance`, :class:`StreakAppearance`), and rain fog beyond the
drawn field (:mod:`.fog`).
"""

from .appearance import StreakAppearance, build_streak_appearance
from .drops import (
    D_MAX_MM,
    D_MIN_MM,
    drop_flux_per_m2_s,
    marshall_palmer_lambda_per_mm,
    number_density_per_m3,
    rain_optical_depth,
    sample_diameters_mm,
    terminal_speed_m_s,
)
from .field import DropField
from .fog import fog_radiance, rain_extinction_per_m, rain_fog_transmittance

__all__ = [
    "D_MAX_MM",
    "D_MIN_MM",
    "DropField",
    "StreakAppearance",
    "build_streak_appearance",
    "drop_flux_per_m2_s",
    "fog_radiance",
    "marshall_palmer_lambda_per_mm",
    "number_density_per_m3",
    "rain_extinction_per_m",
    "rain_fog_transmittance",
    "rain_optical_depth",
    "sample_diameters_mm",
    "terminal_speed_m_s",
]
