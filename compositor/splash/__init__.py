"""The EGSR07 material-based splash model (Garg, Krishnan & Nayar 2007).

Public face of the splash stage: materials (:class:`SplashMaterial`, presets), the droplet
sampler (:func:`sample_splashes`), crown scaling (:func:`crown_size_m`) and editing
(:func:`blend`, :func:`add_bias`, :func:`azimuthal_scale`). Conventions: docs/design.md §5.
"""

from .crown import crown_size_m
from .editing import add_bias, azimuthal_scale, blend
from .model import (
    SURFACE_KEYS,
    SURFACE_ORDERS,
    SplashMaterial,
    list_materials,
    load_material,
)
from .sampler import SplashSample, local_frame, sample_splashes

__all__ = [
    "add_bias",
    "azimuthal_scale",
    "blend",
    "crown_size_m",
    "SURFACE_KEYS",
    "SURFACE_ORDERS",
    "SplashMaterial",
    "SplashSample",
    "list_materials",
    "load_material",
    "local_frame",
    "sample_splashes",
]
