"""Shape of an oscillating rain drop (docs/design.md §7, after GN06 §3).

In drop-local coordinates (``z`` = the symmetry axis, world up; ``x`` = the axis of the
(3, 1) mode) the surface is the star-shaped radius function

    r(ϑ, ϕ, t) = a [1 + ε P₂(cos ϑ) + A₂₀ sin(ω₂ t) P₂(cos ϑ) + A₃₁ sin(ω₃ t) P₃¹(cos ϑ) cos ϕ]

with ``a`` the equivalent-sphere radius, ``ε`` the static oblateness (from the Brandes et al.
2002 axis ratio), and Rayleigh (1879) frequencies ``ω_n² = n(n-1)(n+2) σ / (ρ a³)``.
``P₃¹(x) cos ϕ = -(3/2)(5x² - 1) sin ϑ cos ϕ = -(3/2)(5 u_z² - 1) u_x`` for a unit direction u,
so no trigonometry is needed.
"""

from __future__ import annotations

import math

import numpy as np

from .._constants import WATER_DENSITY_KG_M3, WATER_SURFACE_TENSION_N_M

#: Default amplitude of the axisymmetric (2, 0) oscillation mode, as a fraction of the radius.
#: Our choice: it gives axis-ratio swings of about ±0.06, the order observed for 1–2 mm drops
#: in the field (Beard & Kubesh 1991; Tokay & Beard 1996); GN06 do not print their values.
DEFAULT_A20: float = 0.04
#: Default amplitude of the transverse (3, 1) mode (our choice: half the (2, 0) amplitude).
DEFAULT_A31: float = 0.02

#: max over [-1, 1] of |P₃¹(x)| = (3/2)|5x² - 1| sqrt(1 - x²), reached at x² = 11/15.
P31_BOUND: float = 1.5 * (8.0 / 3.0) * math.sqrt(4.0 / 15.0)


def brandes_axis_ratio(diameter_mm: np.ndarray | float) -> np.ndarray:
    """Mean axis ratio b/a of a falling drop, Brandes, Zhang & Vivekanandan (2002) eq. 2.

    ``b/a = 0.9951 + 0.02510 D - 0.03644 D² + 0.005303 D³ - 0.0002492 D⁴``, D in mm (0.1–8 mm).
    """
    d = np.asarray(diameter_mm, dtype=np.float64)
    return 0.9951 + d * (0.02510 + d * (-0.03644 + d * (0.005303 - 0.0002492 * d)))


def oblateness_from_axis_ratio(axis_ratio: np.ndarray | float) -> np.ndarray:
    """``ε`` with ``(1 + ε) / (1 - ε/2) = b/a``: polar over equatorial radius of ``1 + ε P₂``."""
    q = np.asarray(axis_ratio, dtype=np.float64)
    return 2.0 * (q - 1.0) / (2.0 + q)


def rayleigh_angular_frequency_rad_s(mode_n: int, radius_m: float) -> float:
    """Rayleigh (1879) frequency of oscillation mode ``n`` of a drop of radius ``radius_m``."""
    n = int(mode_n)
    return math.sqrt(n * (n - 1) * (n + 2) * WATER_SURFACE_TENSION_N_M / (WATER_DENSITY_KG_M3 * radius_m**3))


class OscillatingDrop:
    """Surface for :func:`compositor.optics.dielectric.trace_dielectric`, one shape per ray.

    Parameters
    ----------
    rotation : (3, 3) float64
        Rows: the local x (mode axis), y and z (symmetry axis) in the tracing frame.
    c2, c3 : (N,) float64
        Per-ray coefficients of ``P₂(cos ϑ)`` (``ε + A₂₀ sin ω₂t``) and of ``P₃¹ cos ϕ``
        (``A₃₁ sin ω₃t``). Radius a = 1 (geometry is scale free).
    n_march : int
        Samples along a ray before bisection (finds the first crossing).
    n_bisect : int
        Bisection steps (precision ``2 R_b / n_march / 2^n_bisect``).
    """

    def __init__(self, rotation, c2, c3, *, n_march: int = 24, n_bisect: int = 14):
        self.rotation = np.asarray(rotation, dtype=np.float64)
        self.c2 = np.asarray(c2, dtype=np.float64)
        self.c3 = np.asarray(c3, dtype=np.float64)
        self.n_march, self.n_bisect = int(n_march), int(n_bisect)
        # |P2| <= 1 and |(3/2)(5x²-1) sqrt(1-x²)| <= 1.5 * 8/3 * sqrt(4/15) = 2.066 on [-1, 1]
        self.bound = (
            1.0
            + float(np.max(np.abs(self.c2), initial=0.0))
            + P31_BOUND * float(np.max(np.abs(self.c3), initial=0.0))
        )
        self.bound *= 1.0 + 1e-6

    def subset(self, idx: np.ndarray) -> OscillatingDrop:
        out = object.__new__(OscillatingDrop)
        out.rotation, out.n_march, out.n_bisect, out.bound = (
            self.rotation, self.n_march, self.n_bisect, self.bound,
        )  # fmt: skip
        out.c2, out.c3 = self.c2[idx], self.c3[idx]
        return out

    def _f(self, p: np.ndarray, c2: np.ndarray, c3: np.ndarray) -> np.ndarray:
        """Signed distance-like ``|p| - r(p/|p|)``; p (..., 3) local, c2/c3 broadcastable."""
        rho = np.linalg.norm(p, axis=-1)
        inv = 1.0 / np.maximum(rho, 1e-300)
        ux, uz = p[..., 0] * inv, p[..., 2] * inv
        r = 1.0 + c2 * 0.5 * (3.0 * uz * uz - 1.0) - c3 * 1.5 * (5.0 * uz * uz - 1.0) * ux
        return rho - r

    def _local(self, x: np.ndarray) -> np.ndarray:
        return x @ self.rotation.T

    def _bounding(self, o, d):
        b = np.sum(o * d, axis=-1)
        c = np.sum(o * o, axis=-1) - self.bound**2
        disc = b * b - c
        s = np.sqrt(np.where(disc >= 0, disc, np.nan))
        return -b - s, -b + s

    def _first_crossing(self, o, d, t_lo, t_hi, inside: bool) -> np.ndarray:
        """First t in (t_lo, t_hi] where the ray enters (or, from inside, leaves) the drop."""
        ol, dl = self._local(o), self._local(d)
        k = np.arange(1, self.n_march + 1) / self.n_march
        ts = t_lo[:, None] + (t_hi - t_lo)[:, None] * k[None, :]
        pts = ol[:, None, :] + ts[..., None] * dl[:, None, :]
        f = self._f(pts, self.c2[:, None], self.c3[:, None])
        crossed = f > 0 if inside else f < 0
        any_c = crossed.any(axis=1)
        first = np.argmax(crossed, axis=1)
        rows = np.arange(len(o))
        hi = ts[rows, first]
        lo = np.where(first > 0, ts[rows, np.maximum(first - 1, 0)], t_lo)
        for _ in range(self.n_bisect):
            mid = 0.5 * (lo + hi)
            fm = self._f(ol + mid[:, None] * dl, self.c2, self.c3)
            go_hi = fm > 0 if inside else fm < 0
            hi = np.where(go_hi, mid, hi)
            lo = np.where(go_hi, lo, mid)
        return np.where(any_c, hi, np.nan)

    def entry(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        t0, t1 = self._bounding(o, d)
        ok = np.isfinite(t0) & (t1 > 0)
        t_lo = np.where(ok, np.maximum(t0, 0.0), 0.0)
        t_hi = np.where(ok, t1, 1.0)
        t = self._first_crossing(o, d, t_lo, t_hi, inside=False)
        return np.where(ok, t, np.nan)

    def exit(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        _, t1 = self._bounding(o, d)
        t_hi = np.where(np.isfinite(t1), t1, 0.0)
        return self._first_crossing(o, d, np.full(len(o), 1e-7), np.maximum(t_hi, 2e-7), True)

    def normal(self, p: np.ndarray) -> np.ndarray:
        pl = self._local(p)
        rho = np.linalg.norm(pl, axis=-1, keepdims=True)
        u = pl / rho
        ux, uz = u[:, 0], u[:, 2]
        g = np.zeros_like(u)  # dR/du
        g[:, 0] = -1.5 * self.c3 * (5.0 * uz * uz - 1.0)
        g[:, 2] = 3.0 * self.c2 * uz - 15.0 * self.c3 * uz * ux
        g_t = g - np.sum(g * u, axis=-1, keepdims=True) * u
        n = u - g_t / rho
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return n @ self.rotation
