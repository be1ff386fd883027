"""optics stage: the environment-map convention and ray tracing of water under it.

:class:`EnvironmentMap` (lat-long lighting, :mod:`.envmap`), the dielectric ray tracer
(:func:`trace_dielectric`, Fresnel, Snell) and the splash-droplet sprite (:func:`sphere_sprite`,
EGSR07 §6.2).
"""

from .dielectric import Sphere, fresnel_unpolarised, reflect, refract, trace_dielectric
from .envmap import EnvironmentMap, horizontal_basis
from .sprite import sphere_sprite, view_basis

__all__ = [
    "EnvironmentMap",
    "Sphere",
    "fresnel_unpolarised",
    "horizontal_basis",
    "reflect",
    "refract",
    "sphere_sprite",
    "trace_dielectric",
    "view_basis",
]
