"""Streak appearance: our own database of ray-traced oscillating drops (docs/design.md §7, GN06 §3–4).

GN06 render a database of streaks of oscillating drops; it cannot be shipped, so it is built
here per scene from the scene's environment map and cached.

How a texture is made
---------------------
For each view elevation ``e`` (angle of the camera ray to the plane perpendicular to the fall
direction; positive = looking down the fall, at a drop below the camera) and view azimuth ``a``
(angle of the ray around the fall axis from ``h``, the optical axis made perpendicular to the
fall ``f``; positive toward ``f × h``, the image's right for a level camera) the drop is seen
orthographically along ``v = cos e (cos a h + sin a (f × h)) + sin e f``, so it appears moving
along ``s`` = ``f`` projected perpendicular to v; ``c = s × v`` is the across axis (for a level
camera looking ahead: streak down the image, +c = image right). A drop at the edge of a wide
view refracts the environment rotated by its azimuth (issue 15 §3): the database holds the
azimuths of the camera's rays (:func:`view_azimuths_deg`), and each drop takes the layer of
its own ray's nearest (azimuth, elevation).

1. The drop's shape at a time is two numbers, ``(sin ω₂t, sin ω₃t)``; the drop is ray-traced
   (:mod:`compositor.optics.dielectric`, Fresnel, refraction, internal bounces, n = 1.333) on a
   grid of these states, with ``texture width × sub`` columns across ``-a … +a`` and
   ``n_along`` rays along each column.
2. As the drop sweeps over a streak pixel in ``2a / v`` (0.3 ms, < 1/20 of an oscillation
   period), the pixel averages one column of the drop. So the texel at streak position
   (time) ``t`` and across offset ``x`` is the chord-mean radiance ``E(t, x)`` of column ``x``
   of the drop in its shape at ``t``; ``coverage(t, x)`` is that chord over the diameter.
3. Rows run over the exposure (shutter open to close) starting at the layer's oscillation
   phase (``phase / n_phases`` of the (2, 0) period), interpolating bilinearly between the
   traced states.

As in GN06, one drop size (1.6 mm by default) stands for all: a drop's appearance is
dominated by the environment it refracts, which does not depend on its size, and its
oscillation only modulates it.

Photometry for the renderer (GN06): a pixel the drop covers for τ of the exposure T gets
``C = C_bg (1 - τ/T) + E τ/T``. ``textures`` hold ``E``. A renderer that draws the streak as a
rectangle ``2r`` wide (τ = 2r / v_px) should scale τ/T by ``coverage`` (mean π/4 for a sphere)
to keep the drop's energy exactly; one that computes the disc's true chord needs only ``E``.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._constants import WATER_REFRACTIVE_INDEX
from ..errors import SettingsError
from ..optics.dielectric import trace_dielectric
from ..optics.envmap import EnvironmentMap
from .shape import (
    DEFAULT_A20,
    DEFAULT_A31,
    P31_BOUND,
    OscillatingDrop,
    brandes_axis_ratio,
    oblateness_from_axis_ratio,
    rayleigh_angular_frequency_rad_s,
)

#: Bumped whenever the database's meaning changes (invalidates caches).
_DATABASE_VERSION = 1


@dataclass(frozen=True)
class StreakAppearance:
    """A texture array of streaks, one layer per (view azimuth, view elevation, oscillation phase).

    Attributes
    ----------
    textures : (L, h, w, 3) float32
        Scene-linear drop radiance ``E``; axis h along the streak (shutter open -> close),
        axis w across the drop (-r .. +r). ``L = len(azimuths_deg) * len(elevations_deg) *
        n_phases``; layer ``(i_a * len(elevations_deg) + i_e) * n_phases + phase``.
    coverage : (L, h, w) float32
        Chord of the drop's silhouette at each across offset over its diameter (module doc).
    elevations_deg : (E,) float64
        View elevations of the layers.
    n_phases : int
    fall_dir_cam : (3,) float64
        Unit fall direction the streaks were made for.
    exposure_s, diameter_mm : float
    oscillation_period_s : float
        Period of the (2, 0) mode; the field advances each drop's phase by time / period.
    azimuths_deg : (A,) float64
        View azimuths of the layers (module docstring); ``(0,)``: every drop as if on the
        optical axis's vertical plane.
    """

    textures: np.ndarray
    coverage: np.ndarray
    elevations_deg: np.ndarray
    n_phases: int
    fall_dir_cam: np.ndarray
    exposure_s: float
    diameter_mm: float
    oscillation_period_s: float
    azimuths_deg: np.ndarray = field(default_factory=lambda: np.zeros(1))

    def view_azimuth_deg(self, view_dirs_cam: np.ndarray) -> np.ndarray:
        """Azimuth [deg] (N,) of camera rays (N, 3) around the fall axis, from the optical axis."""
        d = np.asarray(view_dirs_cam, dtype=np.float64)
        along, across = azimuth_axes(self.fall_dir_cam)
        return np.degrees(np.arctan2(d @ across, d @ along))

    def view_elevation_deg(self, view_dirs_cam: np.ndarray) -> np.ndarray:
        """Elevation [deg] (N,) of camera rays (N, 3) w.r.t. the plane perpendicular to the fall."""
        d = np.asarray(view_dirs_cam, dtype=np.float64)
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return np.degrees(np.arcsin(np.clip(d @ self.fall_dir_cam, -1.0, 1.0)))

    def layer_for(self, view_dirs_cam: np.ndarray, phase: np.ndarray) -> np.ndarray:
        """Texture layer (N,) int32 for camera rays to the drops (N, 3) and phases (N,) int.

        The nearest tabulated azimuth and elevation; the phase is taken modulo ``n_phases``.
        """
        i_e = nearest_index(self.view_elevation_deg(view_dirs_cam), self.elevations_deg)
        i_a = 0
        if self.azimuths_deg.size > 1:
            i_a = nearest_index(self.view_azimuth_deg(view_dirs_cam), self.azimuths_deg)
        ph = np.mod(np.asarray(phase, dtype=np.int64), self.n_phases)
        return ((i_a * self.elevations_deg.size + i_e) * self.n_phases + ph).astype(np.int32)


def nearest_index(values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(N,) int64: for each of ``values`` (N,) the index of the nearest entry of ``grid``
    (G,), the first one on a tie: ``argmin(|values[:, None] - grid[None, :]|, axis=1)``.

    By bisection for an increasing grid (the database's elevations and azimuths: half the time
    of the (N, G) table for a frame's ~100k drops, 6 against 12 ms); by the table otherwise and for values
    that are not finite (argmin's answer, 0).
    """
    v = np.asarray(values, np.float64)
    g = np.asarray(grid, np.float64)
    if g.size < 2 or not np.all(np.diff(g) > 0) or not np.all(np.isfinite(v)):
        return np.argmin(np.abs(v[:, None] - g[None, :]), axis=1)
    hi = np.minimum(np.searchsorted(g, v), g.size - 1)
    lo = np.maximum(hi - 1, 0)
    return np.where(np.abs(v - g[hi]) < np.abs(v - g[lo]), hi, lo)


#: Largest spacing of the database's view azimuths [deg] (:func:`view_azimuths_deg`): the
#: environment a drop refracts turns with its azimuth; 15 deg is the elevation table's 20 deg
#: spacing, a little finer, for the horizon's lights that sweep across a wide view.
AZIMUTH_STEP_DEG: float = 15.0


def view_azimuths_deg(
    view_dirs_cam: np.ndarray, fall_dir_cam, step_deg: float = AZIMUTH_STEP_DEG
) -> np.ndarray:
    """Azimuths for the database: evenly spaced, at most ``step_deg`` apart, spanning those of
    the given camera rays (e.g. the image's border), symmetric about 0 if the rays are.

    Parameters
    ----------
    view_dirs_cam : (N, 3) ndarray
    fall_dir_cam : (3,) array_like

    Returns
    -------
    (A,) float64
    """
    along, across = azimuth_axes(_unit(fall_dir_cam, "fall direction"))
    d = np.asarray(view_dirs_cam, np.float64).reshape(-1, 3)
    az = np.degrees(np.arctan2(d @ across, d @ along))
    lo, hi = float(az.min()), float(az.max())
    n = max(1, int(math.ceil((hi - lo) / float(step_deg) - 1e-9)) + 1)
    return np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])


def _unit(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(a))
    if not np.all(np.isfinite(a)) or n == 0.0:
        raise SettingsError(f"{what} must be a non-zero finite vector, got {tuple(a)}")
    return a / n


def azimuth_axes(fall_dir_cam) -> tuple[np.ndarray, np.ndarray]:
    """The axes view azimuths are measured with, around the unit fall direction: ``along``,
    the optical axis made perpendicular to the fall (azimuth 0), and ``across = fall x along``
    (azimuth +90 deg); (3,) float64 each."""
    fall = np.asarray(fall_dir_cam, np.float64)
    along = _perp_unit(np.array([0.0, 0.0, 1.0]), fall, np.array([1.0, 0.0, 0.0]))
    return along, np.cross(fall, along)


def _perp_unit(v: np.ndarray, axis: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``v`` made perpendicular to unit ``axis`` and normalised (``fallback`` if degenerate)."""
    for cand in (v, fallback, np.array([0.0, 1.0, 0.0])):
        p = cand - (cand @ axis) * axis
        if np.linalg.norm(p) > 1e-6:
            return p / np.linalg.norm(p)
    raise AssertionError("no perpendicular found")  # unreachable: three independent candidates


def build_streak_appearance(
    envmap: EnvironmentMap,
    fall_dir_cam,
    exposure_s: float,
    *,
    diameter_mm: float = 1.6,
    cache_dir: Path | None = None,
    elevations_deg=(-80.0, -60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0, 80.0),
    azimuths_deg=(0.0,),
    n_phases: int = 10,
    width: int = 16,
    length: int = 64,
    rays_across: int = 2,
    rays_along: int = 16,
    n_states: int = 5,
    a20: float = DEFAULT_A20,
    a31: float = DEFAULT_A31,
    refractive_index: float = WATER_REFRACTIVE_INDEX,
    max_internal_bounces: int = 3,
) -> StreakAppearance:
    """Ray-trace the streak database for one scene (see the module docstring).

    Parameters
    ----------
    envmap : EnvironmentMap
        Scene lighting; its ``up_cam`` is the drop's symmetry axis (in steady wind a drop drifts
        with the air, so the relative airflow, and its axis, stay vertical).
    fall_dir_cam : (3,) array_like
        Direction the drops move in the camera frame (normalised velocity, wind included).
    exposure_s : float
        Exposure T [s]; the texture rows span it.
    diameter_mm : float
        Drop diameter (GN06: 1.6 mm); sets the oblateness and the oscillation frequencies.
    cache_dir : Path or None
        Where to keep ``streaks-<hash>.npz``, keyed by a hash of the envmap and every setting.
    elevations_deg, azimuths_deg, n_phases, width, length : database layout (azimuths: see
        :func:`view_azimuths_deg`; the default ``(0,)`` traces every drop as if it were on the
        optical axis's vertical plane).
    rays_across, rays_along : rays per texel across, rays per column along the drop.
    n_states : int
        Grid size per oscillation mode of the traced shapes (interpolated between).
    a20, a31 : float
        Mode amplitudes (fractions of the radius).
    refractive_index : float
    max_internal_bounces : int

    Returns
    -------
    StreakAppearance
    """
    fall = _unit(fall_dir_cam, "fall direction")
    if not (exposure_s > 0.0) or not math.isfinite(exposure_s):
        raise SettingsError(f"exposure must be a positive number of seconds, got {exposure_s}")
    if not (0.0 < diameter_mm <= 10.0):
        raise SettingsError(f"streak drop diameter must be in (0, 10] mm, got {diameter_mm}")
    elev = np.asarray(elevations_deg, dtype=np.float64).reshape(-1)
    if elev.size == 0 or np.any(np.abs(elev) >= 90.0):
        raise SettingsError(f"view elevations must lie in (-90, 90) degrees, got {elev.tolist()}")
    azim = np.asarray(azimuths_deg, dtype=np.float64).reshape(-1)
    if azim.size == 0 or not np.all(np.abs(azim) < 180.0):
        raise SettingsError(f"view azimuths must lie in (-180, 180) degrees, got {azim.tolist()}")
    ints = dict(n_phases=n_phases, width=width, length=length, rays_across=rays_across,
                rays_along=rays_along, n_states=n_states)  # fmt: skip
    for name, val in ints.items():
        if int(val) < (2 if name == "n_states" else 1):
            raise SettingsError(f"{name} must be a positive integer, got {val}")
    settings = dict(
        version=_DATABASE_VERSION, fall=fall.tolist(), exposure_s=float(exposure_s),
        diameter_mm=float(diameter_mm), elevations_deg=elev.tolist(), a20=float(a20),
        a31=float(a31), n=float(refractive_index), bounces=int(max_internal_bounces),
        up=np.asarray(envmap.up_cam, float).tolist(), **{k: int(v) for k, v in ints.items()},
    )  # fmt: skip
    if azim.tolist() != [0.0]:  # the key of a one-azimuth database is what it was before
        settings["azimuths_deg"] = azim.tolist()
    key = _cache_key(envmap, settings)
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"streaks-{key[:24]}.npz"
        cached = _load(path, settings)
        if cached is not None:
            return cached

    radius_m = 0.5e-3 * float(diameter_mm)
    w2 = rayleigh_angular_frequency_rad_s(2, radius_m)
    w3 = rayleigh_angular_frequency_rad_s(3, radius_m)
    eps = float(oblateness_from_axis_ratio(brandes_axis_ratio(diameter_mm)))
    up = _unit(envmap.up_cam, "envmap up")
    h_axis, side = azimuth_axes(fall)

    states = np.linspace(-1.0, 1.0, int(n_states))
    # every (azimuth, elevation) view is traced; lsum: (A E, S, S, w, 3) radiance summed over
    # a column's rays, hits: (A E, S, S, w)
    parts = [
        _trace_states(
            envmap, fall, up, math.cos(math.radians(a)) * h_axis + math.sin(math.radians(a)) * side,
            elev, states, eps, float(a20), float(a31), int(width), int(rays_across),
            int(rays_along), float(refractive_index), int(max_internal_bounces),
        )
        for a in azim
    ]  # fmt: skip
    lsum = np.concatenate([p[0] for p in parts])
    hits = np.concatenate([p[1] for p in parts])

    period_s = 2.0 * math.pi / w2
    n_ph, n_len = int(n_phases), int(length)
    t = np.arange(n_ph)[:, None] / n_ph * period_s + (np.arange(n_len)[None, :] + 0.5) / n_len * float(
        exposure_s
    )  # (P, h)
    g2 = _grid_weights(np.sin(w2 * t), states)
    g3 = _grid_weights(np.sin(w3 * t), states)
    # bilinear in the two mode states: (P, h, S) x (P, h, S) -> (E, P, h, w)
    l_i = np.einsum("phi,phj,eijwc->ephwc", g2, g3, lsum)
    n_i = np.einsum("phi,phj,eijw->ephw", g2, g3, hits)
    with np.errstate(invalid="ignore", divide="ignore"):
        tex = np.where(n_i[..., None] > 0, l_i / n_i[..., None], 0.0)
    bound_span = 2.0 * _bound(eps, a20, a31)  # rays along span the bounding diameter
    cov = n_i * (bound_span / int(rays_along)) / int(rays_across) / 2.0
    n_layers = azim.size * elev.size * n_ph
    app = StreakAppearance(
        textures=tex.reshape(n_layers, n_len, int(width), 3).astype(np.float32),
        coverage=cov.reshape(n_layers, n_len, int(width)).astype(np.float32),
        elevations_deg=elev,
        n_phases=n_ph,
        fall_dir_cam=fall,
        exposure_s=float(exposure_s),
        diameter_mm=float(diameter_mm),
        oscillation_period_s=period_s,
        azimuths_deg=azim,
    )
    if path is not None:
        _save(path, app, settings)
    return app


def _bound(eps: float, a20: float, a31: float) -> float:
    return 1.0 + max(abs(eps + a20), abs(eps - a20)) + P31_BOUND * abs(a31)


def _grid_weights(values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear-interpolation weights (..., S) of ``values`` on the regular ``grid``."""
    s = grid.size
    x = (np.clip(values, grid[0], grid[-1]) - grid[0]) / (grid[-1] - grid[0]) * (s - 1)
    i0 = np.minimum(np.floor(x).astype(np.int64), s - 2)
    fr = x - i0
    w = np.zeros(values.shape + (s,))
    np.put_along_axis(w, i0[..., None], (1.0 - fr)[..., None], axis=-1)
    np.put_along_axis(w, (i0 + 1)[..., None], fr[..., None], axis=-1)
    return w


def _trace_states(envmap, fall, up, h_axis, elev, states, eps, a20, a31, width, sub, n_along,
                  n_index, bounces):  # fmt: skip
    """Radiance sums and hit counts per (elevation, state2, state3, column)."""
    n_e, n_s = elev.size, states.size
    bound = _bound(eps, a20, a31)
    xs = ((np.arange(width * sub) + 0.5) / (width * sub)) * 2.0 - 1.0  # across -a..a
    ys = ((np.arange(n_along) + 0.5) / n_along) * 2.0 * bound - bound  # along, whole drop
    lsum = np.zeros((n_e, n_s, n_s, width, 3))
    hits = np.zeros((n_e, n_s, n_s, width))
    s2, s3 = np.meshgrid(states, states, indexing="ij")
    c2 = (eps + a20 * s2).reshape(-1)
    c3 = (a31 * s3).reshape(-1)
    n_shapes = c2.size
    for ie, e_deg in enumerate(elev):
        e = math.radians(e_deg)
        v = math.cos(e) * h_axis + math.sin(e) * fall
        s_axis = _perp_unit(fall, v, up)
        c_axis = np.cross(s_axis, v)
        x_l = _perp_unit(c_axis, up, h_axis)
        rot = np.stack([x_l, np.cross(up, x_l), up])
        # rays: (shape, along, across)
        o = -3.0 * bound * v + ys[:, None, None] * s_axis + xs[None, :, None] * c_axis  # (along, across, 3)
        o = np.broadcast_to(o, (n_shapes,) + o.shape).reshape(-1, 3)
        d = np.broadcast_to(v, o.shape)
        per_shape = n_along * xs.size
        surf = OscillatingDrop(rot, np.repeat(c2, per_shape), np.repeat(c3, per_shape))
        rad, hit = trace_dielectric(
            o, d, surf, envmap.radiance, refractive_index=n_index, max_internal_bounces=bounces
        )
        rad = rad.reshape(n_s, n_s, n_along, width, sub, 3).sum(axis=(2, 4))
        cnt = hit.reshape(n_s, n_s, n_along, width, sub).sum(axis=(2, 4))
        lsum[ie] = rad
        hits[ie] = cnt
    return lsum, hits


def _cache_key(envmap: EnvironmentMap, settings: dict) -> str:
    h = hashlib.sha256()
    lat = np.ascontiguousarray(envmap.latlong, dtype=np.float32)
    h.update(str(lat.shape).encode())
    h.update(lat.tobytes())
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()


def _load(path: Path, settings: dict) -> StreakAppearance | None:
    """The cached database at ``path``, or None if absent, unreadable or for other settings."""
    try:
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as z:
            if json.loads(str(z["settings"])) != json.loads(json.dumps(settings)):
                return None
            return StreakAppearance(
                textures=z["textures"].astype(np.float32),
                coverage=z["coverage"].astype(np.float32),
                elevations_deg=z["elevations_deg"].astype(np.float64),
                n_phases=int(z["n_phases"]),
                fall_dir_cam=z["fall_dir_cam"].astype(np.float64),
                exposure_s=float(z["exposure_s"]),
                diameter_mm=float(z["diameter_mm"]),
                oscillation_period_s=float(z["oscillation_period_s"]),
                azimuths_deg=z["azimuths_deg"].astype(np.float64) if "azimuths_deg" in z else np.zeros(1),
            )
    except (OSError, ValueError, KeyError):
        return None  # a damaged cache entry is rebuilt, never trusted


def _save(path: Path, app: StreakAppearance, settings: dict) -> None:
    """Keep the database in the cache, atomically (``compositor._atomic``: a crash never leaves
    a partial entry). The cache only saves time: a folder that cannot be created or written
    (read-only home, full disk) costs a warning, and the render goes on without it."""
    from .._atomic import atomic_target
    from ..errors import RainifyError, RainifyWarning

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_target(path) as tmp, open(tmp, "wb") as fh:
            np.savez(
                fh,
                settings=np.array(json.dumps(settings)),
                textures=app.textures,
                coverage=app.coverage,
                elevations_deg=app.elevations_deg,
                n_phases=np.array(app.n_phases),
                fall_dir_cam=app.fall_dir_cam,
                exposure_s=np.array(app.exposure_s),
                diameter_mm=np.array(app.diameter_mm),
                oscillation_period_s=np.array(app.oscillation_period_s),
                azimuths_deg=app.azimuths_deg,
            )
    except (OSError, RainifyError) as exc:
        reason = getattr(exc, "problem", None) or getattr(exc, "strerror", None) or str(exc)
        warnings.warn(
            RainifyWarning(
                f"{path.parent}: cannot keep the streak database in the cache ({reason}); "
                "rendering without it (set RAINIFY_CACHE to a writable folder to keep it)"
            ),
            stacklevel=3,
        )
