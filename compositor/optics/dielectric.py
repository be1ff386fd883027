"""Ray tracing of transparent water bodies under an environment map.

Geometric optics of a dielectric body in air (refractive index ``n``): at the first surface a
ray splits by Fresnel into a reflected part and a refracted part; the refracted part bounces
inside, and at every internal hit leaves with ``1 - F`` and reflects with ``F`` (total internal
reflection: ``F = 1``). Radiance along a refracted ray scales by ``n²`` going in and ``1/n²``
going out, which cancel, so the radiance a camera ray sees is

    L = F₀ L_env(r₀) + Σ_k (1 - F₀) Π_{j<k} F_j (1 - F_k) L_env(t_k) + residual,

with ``r₀`` the external reflection and ``t_k`` the exit directions. After
``max_internal_bounces`` the remaining weight is credited with the environment along the
last internal direction (an approximation that keeps the body lossless; with a sphere and
n = 1.333 less than 0.1 % of the weight remains after four bounces at most impact parameters).

Light is unpolarised; Fresnel reflectance is the mean of the s and p terms (Born & Wolf §1.5).
Surfaces are given as objects with ``entry(o, d)``, ``exit(o, d)`` (distances, NaN = miss) and
``normal(p)`` (outward unit normal), all vectorised over rays; a surface with per-ray
parameters also has ``subset(idx)``, called once with the rays that hit.
"""

from __future__ import annotations

import numpy as np

from .._constants import WATER_REFRACTIVE_INDEX


def fresnel_unpolarised(cos_i: np.ndarray, n1: float, n2: float) -> np.ndarray:
    """Fresnel reflectance of unpolarised light, going from index ``n1`` into ``n2``.

    Parameters
    ----------
    cos_i : array_like
        Cosine of the angle of incidence (>= 0).
    n1, n2 : float
        Refractive indices of the incident and transmitting media.

    Returns
    -------
    ndarray
        Reflectance in [0, 1]; 1 under total internal reflection.
    """
    ci = np.clip(np.asarray(cos_i, dtype=np.float64), 0.0, 1.0)
    sin_t2 = (n1 / n2) ** 2 * (1.0 - ci * ci)
    tir = sin_t2 >= 1.0
    ct = np.sqrt(np.clip(1.0 - sin_t2, 0.0, 1.0))
    rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
    rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    return np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))


def reflect(d: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Mirror directions ``d`` (N, 3) about unit normals (N, 3)."""
    return d - 2.0 * np.sum(d * normal, axis=-1, keepdims=True) * normal


def refract(d: np.ndarray, normal: np.ndarray, eta: float) -> tuple[np.ndarray, np.ndarray]:
    """Snell refraction of unit directions ``d`` through a surface with unit ``normal``.

    ``normal`` faces the incident side (``d · normal < 0``); ``eta = n1 / n2``. Returns the
    refracted unit directions (N, 3) and a mask (N,) of total internal reflection (where the
    direction returned is the mirror direction).
    """
    cos_i = -np.sum(d * normal, axis=-1)
    sin_t2 = eta * eta * (1.0 - cos_i * cos_i)
    tir = sin_t2 >= 1.0
    cos_t = np.sqrt(np.clip(1.0 - sin_t2, 0.0, 1.0))
    t = eta * d + (eta * cos_i - cos_t)[..., None] * normal
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    return np.where(tir[..., None], reflect(d, normal), t), tir


class Sphere:
    """A sphere of radius ``radius`` centred at the origin (analytic intersections)."""

    def __init__(self, radius: float = 1.0):
        self.radius = float(radius)

    def _roots(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b = np.sum(o * d, axis=-1)
        c = np.sum(o * o, axis=-1) - self.radius**2
        disc = b * b - c
        s = np.sqrt(np.where(disc >= 0, disc, np.nan))
        return -b - s, -b + s

    def entry(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        t0, _ = self._roots(o, d)
        return np.where(t0 > 0, t0, np.nan)

    def exit(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        _, t1 = self._roots(o, d)
        return np.where(t1 > 0, t1, np.nan)

    def normal(self, p: np.ndarray) -> np.ndarray:
        return p / np.linalg.norm(p, axis=-1, keepdims=True)


def trace_dielectric(
    origins: np.ndarray,
    directions: np.ndarray,
    surface,
    radiance_fn,
    *,
    refractive_index: float = WATER_REFRACTIVE_INDEX,
    max_internal_bounces: int = 4,
) -> tuple[np.ndarray, np.ndarray]:
    """Radiance seen along camera rays through a transparent body.

    Parameters
    ----------
    origins, directions : (N, 3) float64
        Ray origins (outside the body) and unit directions.
    surface : object
        ``entry``, ``exit`` and ``normal`` as in the module docstring.
    radiance_fn : callable
        ``radiance_fn(dirs (M, 3)) -> (M, 3)`` environment radiance seen along ``dirs``
        (e.g. :meth:`compositor.optics.envmap.EnvironmentMap.radiance`).
    refractive_index : float
        Of the body (air outside: 1).
    max_internal_bounces : int
        Internal reflections followed before the remainder is credited (module docstring).

    Returns
    -------
    radiance : (N, 3) float64
        Radiance of the rays that hit (zero where they miss).
    hit : (N,) bool
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    n = float(refractive_index)
    out = np.zeros((len(o), 3))
    t = surface.entry(o, d)
    hit = np.isfinite(t)
    idx = np.nonzero(hit)[0]
    if idx.size == 0:
        return out, hit
    if hasattr(surface, "subset"):  # surfaces with per-ray parameters
        surface = surface.subset(idx)
    d = d[idx]
    p = o[idx] + t[idx, None] * d
    nrm = surface.normal(p)
    cos_i = -np.sum(d * nrm, axis=-1)
    f0 = fresnel_unpolarised(cos_i, 1.0, n)
    acc = f0[:, None] * radiance_fn(reflect(d, nrm))
    d, _ = refract(d, nrm, 1.0 / n)
    weight = 1.0 - f0
    for bounce in range(max_internal_bounces + 1):
        t_exit = surface.exit(p, d)
        # numerical misses (grazing) leave through where they are
        t_exit = np.where(np.isfinite(t_exit), t_exit, 0.0)
        p = p + t_exit[:, None] * d
        nrm = surface.normal(p)
        cos_in = np.clip(np.sum(d * nrm, axis=-1), 0.0, 1.0)
        f = fresnel_unpolarised(cos_in, n, 1.0)
        d_out, tir = refract(d, -nrm, n)
        leave = np.where(tir, 0.0, weight * (1.0 - f))
        acc += leave[:, None] * radiance_fn(d_out)
        weight = weight * f
        d = reflect(d, -nrm)
        if bounce == max_internal_bounces:
            acc += weight[:, None] * radiance_fn(d)
    out[idx] = acc
    return out, hit
