"""rain stage: GN06 rain drops, their deterministic field and their streak appearance.

Public surface (DESIGN §7): drop sizes and speeds (:mod:`.drops`), the wrapping drop field
(:class:`DropField`), and the ray-traced oscillating-drop streak database
(:func:`build_streak_appearance`, :class:`StreakAppearance`).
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

__all__ = [
    "D_MAX_MM",
    "D_MIN_MM",
    "DropField",
    "StreakAppearance",
    "build_streak_appearance",
    "drop_flux_per_m2_s",
    "marshall_palmer_lambda_per_mm",
    "number_density_per_m3",
    "rain_optical_depth",
    "sample_diameters_mm",
    "terminal_speed_m_s",
]
