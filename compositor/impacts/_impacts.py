"""Where and when raindrops (and drips) hit the visible surfaces (docs/design.md §4, §7; issue 5 §1).

Rain. The drops crossing a horizontal square metre per second are F = ∫ n(D) v(D) dD
(``drop_flux_per_m2_s``). A surface element of area A with unit normal n receives the drops whose
velocity relative to it, v_rel = -u v_T + w_h - v_surface, points into it, at the rate

    rate = F / v_rep * max(0, -n . v_rel,rep) * A,

which is F max(0, n . u) A (the brief's F max(0, n . (-d)) A) in still air over a still surface,
and counts the extra drops a wind-tilted fall or a moving surface sweeps up otherwise. v_rep is
the number-weighted mean terminal speed (∫ n v dD / ∫ n dD), so F / v_rep is the number density of
drops in the air. w_h is the wind's horizontal part (the drops drift with it; an updraft is not
modelled). Rain occlusion by overhangs is ignored: every pixel whose surface faces the rain gets
rain, also under a roof (the depth map does not say what is above the visible surface).

Impacts are Poisson per pixel per frame interval ``[k/fps, (k+1)/fps)``, drawn per tile of
:data:`TILE_PX` x :data:`TILE_PX` pixels from a random stream keyed by (seed, frame, tile), so a
frame always gets the same impacts whatever else is rendered, and a tile's impacts do not depend on
the other tiles. Per tile, the count is Poisson with the tile's total rate and each impact picks its
pixel with probability rate / tile rate: independent Poisson counts per pixel are exactly a
Poisson total split multinomially, and this draws one Poisson number per tile instead of 4096
(issue 17). Inside a pixel the position is uniform in the image footprint, mapped to the pixel's
tangent plane; the time is uniform in the interval; the drop diameter follows the flux-weighted
size distribution (drops that hit are weighted by their fall speed), drawn by inverting its
closed-form CDF; the impact velocity is v_rel of that drop. An impact whose own v_rel does not
enter the surface (possible only with wind or motion) is discarded.

The tile streams are one Philox-4x64 counter-based generator (Salmon et al., "Parallel random
numbers: as easy as 1, 2, 3", SC 2011) per frame, keyed by (seed, frame), with tile (ty, tx)
starting at counter ``(0, 0, ty, tx)``: the blocks are 2^128 draws apart, so they never overlap,
and positioning the generator at a tile costs one state assignment (~5 us) where a keyed
SeedSequence + PCG64 costs ~40 us.

Drips (EGSR07 abstract: windowsills, trees, rooftops) fall regularly at their rate, with a phase
keyed by (seed, drip index), from their height straight down onto their image point; their impact
speed follows from the height with quadratic drag toward the terminal speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SettingsError
from ._ballistics import drop_speed_after_fall_m_s

#: Side of the square pixel tiles that own an independent random stream [px]. Changing it
#: changes the realisation (not the statistics).
TILE_PX: int = 64

#: Stream identifiers mixed into the seed sequences (distinct random streams of this stage).
STREAM_RAIN_IMPACTS: int = 0x5E1A5401
STREAM_DRIPS: int = 0x5E1A5402
STREAM_SPLASHES: int = 0x5E1A5403

#: Impacts per frame are numbered with ``event = frame * EVENT_STRIDE + index``.
EVENT_STRIDE: int = 1_000_000_000


def _u64(value: int) -> int:
    return int(value) & 0xFFFF_FFFF_FFFF_FFFF


def keyed_rng(seed: int, *key: int) -> np.random.Generator:
    """A Generator that is a pure function of ``(seed, *key)`` (negative ints allowed)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([_u64(seed), *map(_u64, key)])))


@dataclass(frozen=True)
class Impacts:
    """The impacts of one frame interval.

    Attributes
    ----------
    frame : int
    event : (E,) int64
        Global impact key ``frame * EVENT_STRIDE + index``.
    time_s : (E,) float64
        Impact time (frame k covers ``[k/fps, (k+1)/fps)``).
    position_cam_m : (E, 3) float64
        Impact point on the surface.
    pixel_xy : (E, 2) float64
        Its continuous image coordinates.
    label : (E,) int32
        Mask label of the impact pixel.
    material_id : (E,) int32
        Key of the splash material (the label, or a drip's named material).
    normal_cam : (E, 3) float64
        Unit surface normal.
    fall_direction_cam : (E, 3) float64
        Unit direction of the drop's velocity relative to the surface.
    impact_speed_m_s : (E,) float64
        Relative impact speed.
    drop_diameter_mm : (E,) float64
    alpha_deg : (E,) float64
        Inclination of the relative impact direction (0 = head-on).
    lod_uniform : (E,) float64
        The event's uniform variate for the level-of-detail decision.
    crown_life_s : (E,) float64
        Life of the crown, if the splash forms one (10-20 ms, EGSR07 §6.2).
    is_drip : (E,) bool
    """

    frame: int
    event: np.ndarray
    time_s: np.ndarray
    position_cam_m: np.ndarray
    pixel_xy: np.ndarray
    label: np.ndarray
    material_id: np.ndarray
    normal_cam: np.ndarray
    fall_direction_cam: np.ndarray
    impact_speed_m_s: np.ndarray
    drop_diameter_mm: np.ndarray
    alpha_deg: np.ndarray
    lod_uniform: np.ndarray
    crown_life_s: np.ndarray
    is_drip: np.ndarray

    def __len__(self) -> int:
        return int(self.event.shape[0])

    @property
    def drop_radius_m(self) -> np.ndarray:
        return self.drop_diameter_mm * 0.5e-3

    @staticmethod
    def from_columns(frame: int, parts: list[dict]) -> Impacts:
        """Join column dicts (rain first, then drips) into the frame's impacts and number them."""
        from ._crowns import CROWN_LIFE_RANGE_S

        parts = [p for p in parts if len(p["time_s"])] or [_empty_columns()]
        cols = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        u = cols.pop("crown_life_u")
        lo, hi = CROWN_LIFE_RANGE_S
        cols["crown_life_s"] = lo + (hi - lo) * u
        cos_a = np.clip(-np.sum(cols["normal_cam"] * cols["fall_direction_cam"], axis=-1), -1.0, 1.0)
        cols["alpha_deg"] = np.degrees(np.arccos(cos_a))
        e = cols["time_s"].shape[0]
        event = np.int64(frame) * EVENT_STRIDE + np.arange(e, dtype=np.int64)
        return Impacts(frame=int(frame), event=event, **cols)

    def subset(self, index: np.ndarray) -> Impacts:
        """The impacts at ``index`` (keeping their event keys)."""
        kw = {f: getattr(self, f)[index] for f in self.__dataclass_fields__ if f != "frame"}
        return Impacts(frame=self.frame, **kw)


def tangent_plane_points(geometry, pixel_xy: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Points where the rays through ``pixel_xy`` meet the tangent planes of pixels (rows, cols).

    Parameters
    ----------
    geometry : SceneGeometry
    pixel_xy : (E, 2) ndarray
        Continuous image coordinates of the rays.
    rows, cols : (E,) int ndarray
        The pixel whose surface point and normal define the plane.

    Returns
    -------
    (E, 3) float64
        Camera-frame points; the pixel's own surface point where the ray grazes the plane.
    """
    w = geometry.depth_m.shape[1]
    return _tangent_plane_points_flat(geometry, pixel_xy, np.asarray(rows) * w + np.asarray(cols))


def _gather_pixels(image: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(E, C) float64 values of an (H, W, C) image at flat pixel indices ``flat`` (E,): one
    ``take`` on the (H*W, C) view, ~3x faster than ``image[rows, cols]``."""
    return np.take(image.reshape(-1, image.shape[-1]), flat, axis=0).astype(np.float64)


def _gather_normals(geometry, flat: np.ndarray) -> np.ndarray:
    """(E, 3) float64 normals of ``geometry`` at flat pixel indices ``flat`` (E,).

    From the geometry's surface table where it has one (its normals are a strided view of the
    table's first three columns, and ``take`` would first copy that whole view: 24 MB and
    ~30 ms at 1080p), else from ``normals_cam``; the same floats either way.
    """
    table = getattr(geometry, "surface_table", None)
    if table is None:
        return _gather_pixels(geometry.normals_cam, flat)
    return np.take(table, flat, axis=0)[:, :3].astype(np.float64)


def _tangent_plane_points_flat(geometry, pixel_xy: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """:func:`tangent_plane_points` with the planes' pixels given as flat indices ``row * W + col``."""
    intr = geometry.intrinsics
    ray = np.stack(
        [(pixel_xy[:, 0] - intr.cx) / intr.fx, (pixel_xy[:, 1] - intr.cy) / intr.fy, np.ones(len(flat))],
        axis=-1,
    )
    n = _gather_normals(geometry, flat)
    p = geometry.points_at(flat).astype(np.float64)
    n_dot_r = np.sum(n * ray, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.sum(n * p, axis=-1) / n_dot_r
    cos = np.abs(n_dot_r) / np.linalg.norm(ray, axis=-1)
    ok = np.isfinite(t) & (t > 0) & (cos > 0.05)
    return np.where(ok[:, None], ray * np.where(ok, t, 0.0)[:, None], p)


def _search_in_tiles(cdf: np.ndarray, start: np.ndarray, end: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Per element, the first index k in ``[start, end)`` with ``cdf[k] > u`` (the inverse of each
    tile's discrete CDF), as a vectorised bisection.

    Parameters
    ----------
    cdf : (P,) float64
        Concatenated per-tile CDFs, each increasing and ending at 1.
    start, end : (E,) int64
        Each element's tile range in ``cdf``.
    u : (E,) float64
        Uniforms in [0, 1).

    Returns
    -------
    (E,) int64
        Indices into ``cdf``; pixel k is picked with probability ``cdf[k] - cdf[k - 1]``.

    One ``searchsorted`` over all P = H x W entries with unsorted keys costs ~4x more at 1080p:
    each of its probes is a cache miss in the 16 MB array, where a bisection inside one tile
    stays in the tile's 32 KB.
    """
    lo = start.copy()
    hi = end - 1  # cdf[end - 1] = 1 > u: the answer is in [lo, hi]
    while True:
        open_ = lo < hi
        if not open_.any():
            return lo
        mid = (lo + hi) >> 1
        right = cdf[mid] <= u
        lo = np.where(open_ & right, mid + 1, lo)
        hi = np.where(open_ & ~right, mid, hi)


class RainImpactField:
    """Expected impact rates of a static scene and their per-frame Poisson realisation.

    Parameters
    ----------
    geometry : SceneGeometry
    rain_rate_mm_h : float
        Rain rate R (0 = no rain impacts).
    fps : float
    wind_m_s : (3,) ndarray
        Wind velocity, camera frame [m/s].
    seed : int
    splash_labels : set of int
        Labels that splash (their material is not None).
    """

    def __init__(self, geometry, rain_rate_mm_h: float, fps: float, wind_m_s, seed: int, splash_labels):
        from ..rain.drops import terminal_speed_m_s

        self._terminal_speed_m_s = terminal_speed_m_s
        self.geometry = geometry
        self.rain_rate_mm_h = float(rain_rate_mm_h)
        self.fps = float(fps)
        self.seed = int(seed)
        up = np.asarray(geometry.up_cam, np.float64)
        self.up = up / np.linalg.norm(up)
        w = np.zeros(3) if wind_m_s is None else np.asarray(wind_m_s, np.float64).reshape(3)
        self.wind_horizontal_m_s = w - np.dot(w, self.up) * self.up
        h, wdt = geometry.depth_m.shape
        labels = np.asarray(geometry.labels)
        # a per-pixel surface velocity only where some label moves (a still scene keeps none)
        v_surf = np.zeros(3)
        if geometry.surface_velocity_m_s:
            v_surf = np.zeros((h, wdt, 3))
            for label, vel in geometry.surface_velocity_m_s.items():
                v_surf[labels == label] = np.asarray(vel, np.float64).reshape(3)
        self._surface_velocity_map = v_surf if v_surf.ndim == 3 else None
        self._splash_labels = frozenset(int(k) for k in splash_labels)
        rate = self._rate_map()
        # the (H, W) float64 map is not kept (16 MB at 1080p, held for the whole render, issue
        # 17's peak memory): the tile tables below are what sampling needs, its total what the
        # expected counts need; rate_per_s recomputes the map, the same floats, on request
        self._total_rate_per_s = float(rate.sum())
        self._build_tile_tables(rate)
        del rate
        if self.rain_rate_mm_h > 0:
            self._diameter_table = _flux_weighted_diameter_table(self.rain_rate_mm_h)

    @property
    def rate_per_s(self) -> np.ndarray:
        """(H, W) float64 expected rain impacts per second of each pixel [1/s].

        Computed on each access (:meth:`_rate_map`: ~16 MB and ~0.1 s at 1080p), not kept.
        """
        return self._rate_map()

    def _rate_map(self) -> np.ndarray:
        """(H, W) float64 expected rain impacts per second of each pixel [1/s] (zero where the
        pixel has no normal or area, or its label does not splash)."""
        from ..rain.drops import drop_flux_per_m2_s, mean_terminal_speed_m_s

        geometry = self.geometry
        h, wdt = geometry.depth_m.shape
        labels = np.asarray(geometry.labels)
        splash_labels = self._splash_labels
        # the rate is computed on the usable pixels only (a 1080p frame has 2M: full-image
        # float64 (H, W, 3) temporaries cost ~0.3 s and ~150 MB of peak memory, issue 17)
        area32 = geometry.pixel_area_m2
        n = geometry.normals_cam  # a component sum is finite iff all three are (unit vectors)
        usable = np.isfinite(area32) & np.isfinite(n[..., 0] + n[..., 1] + n[..., 2])
        usable &= np.isin(labels, np.fromiter(splash_labels, np.int64, len(splash_labels)))
        rate = np.zeros((h, wdt))
        if self.rain_rate_mm_h > 0 and usable.any():
            flux = drop_flux_per_m2_s(self.rain_rate_mm_h)
            v_rep = mean_terminal_speed_m_s(self.rain_rate_mm_h)
            flat = np.flatnonzero(usable)
            normals = geometry.normals_cam.reshape(-1, 3)[flat].astype(np.float64)
            v_rel = -self.up * v_rep + self.wind_horizontal_m_s
            if self._surface_velocity_map is not None:
                v_rel = v_rel - self._surface_velocity_map.reshape(-1, 3)[flat]
            into = -(normals @ v_rel if v_rel.ndim == 1 else np.einsum("ij,ij->i", normals, v_rel))
            area = area32.reshape(-1)[flat].astype(np.float64)
            rate.reshape(-1)[flat] = flux / v_rep * np.maximum(into, 0.0) * area
        return rate

    def _build_tile_tables(self, rate: np.ndarray) -> None:
        """The tiles with rain and, per tile, its pixels of positive rate with their cumulative
        share of the tile's rate.

        ``_pixel_cdf[_tile_start[j]:_tile_end[j]]`` is tile j's cumulative rate share over its
        pixels ``_pixel_flat`` (flat image indices), ending at exactly 1.
        """
        h, wdt = rate.shape
        self.tiles = []
        rates, keys, flats, starts = [], [], [], []
        n = 0
        for y0 in range(0, h, TILE_PX):
            for x0 in range(0, wdt, TILE_PX):
                sub = rate[y0 : y0 + TILE_PX, x0 : x0 + TILE_PX]
                r, c = np.nonzero(sub > 0)
                if r.size == 0:
                    continue
                w = sub[r, c]
                total = float(w.sum())
                cdf = np.cumsum(w) / total
                cdf[-1] = 1.0
                keys.append(cdf)
                flats.append(((r + y0) * wdt + (c + x0)).astype(np.int32))
                starts.append(n)
                n += r.size
                rates.append(total)
                self.tiles.append((y0 // TILE_PX, x0 // TILE_PX))
        self._tile_rate_per_s = np.array(rates, np.float64)
        self._tile_start = np.array(starts, np.int64)
        self._tile_end = np.append(self._tile_start[1:], n).astype(np.int64)
        self._pixel_cdf = np.concatenate(keys) if keys else np.zeros(0)
        self._pixel_flat = np.concatenate(flats) if flats else np.zeros(0, np.int32)

    def expected_impacts_per_frame(self) -> float:
        return self._total_rate_per_s / self.fps

    def total_rate_per_s(self) -> float:
        """Expected rain impacts per second over the whole view [1/s] (the sum of
        :attr:`rate_per_s`, kept from construction)."""
        return self._total_rate_per_s

    def _surface_velocity_at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(N, 3) surface velocity of pixels (rows, cols) [m/s, camera frame]."""
        if self._surface_velocity_map is None:
            return np.zeros((np.size(rows), 3))
        return self._surface_velocity_map[rows, cols]

    def sample(self, frame: int) -> dict:
        """The rain impacts of one frame as columns (see :class:`Impacts`), in tile order."""
        g = self.geometry
        dt = 1.0 / self.fps
        if not self.tiles:
            return _empty_columns()
        key = np.random.SeedSequence([_u64(self.seed), STREAM_RAIN_IMPACTS, _u64(frame)]).generate_state(
            2, np.uint64
        )
        bits = np.random.Philox(key=key)
        rng = np.random.Generator(bits)
        state = bits.state
        counter = state["state"]["counter"]
        counts = np.zeros(len(self.tiles), np.int64)
        blocks = []
        for j, (ty, tx) in enumerate(self.tiles):
            counter[:] = (0, 0, ty, tx)
            state["buffer_pos"] = 4  # the 4-word output buffer is empty: start at the counter
            bits.state = state
            n = int(rng.poisson(self._tile_rate_per_s[j] * dt))
            if n:
                counts[j] = n
                # per impact: pixel choice, u, v in the pixel, time, diameter, LOD, crown life
                blocks.append(rng.random((n, _UNIFORMS_PER_IMPACT)))
        if not blocks:
            return _empty_columns()
        u = np.concatenate(blocks)
        tile = np.repeat(np.arange(len(self.tiles)), counts)
        flat = self._pixel_flat[
            _search_in_tiles(self._pixel_cdf, self._tile_start[tile], self._tile_end[tile], u[:, 0])
        ]
        rows, cols = np.divmod(flat.astype(np.int64), g.depth_m.shape[1])
        pixel_xy = np.stack([cols, rows], axis=-1) + u[:, 1:3]
        diam = _flux_weighted_diameters_mm(u[:, 4], self.rain_rate_mm_h, self._diameter_table)
        v_t = self._terminal_speed_m_s(diam)
        v_rel = -v_t[:, None] * self.up + self.wind_horizontal_m_s - self._surface_velocity_at(rows, cols)
        normal = _gather_normals(g, flat)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        speed = np.linalg.norm(v_rel, axis=-1)
        keep = (speed > 0) & (np.sum(normal * v_rel, axis=-1) < 0)
        direction = v_rel / np.where(speed > 0, speed, 1.0)[:, None]
        cols_out = {
            "time_s": frame * dt + dt * u[:, 3],
            "position_cam_m": _tangent_plane_points_flat(g, pixel_xy, flat),
            "pixel_xy": pixel_xy,
            "label": np.asarray(g.labels).reshape(-1)[flat].astype(np.int32),
            "normal_cam": normal,
            "fall_direction_cam": direction,
            "impact_speed_m_s": speed,
            "drop_diameter_mm": diam,
            "lod_uniform": u[:, 5],
            "crown_life_u": u[:, 6],
            "is_drip": np.zeros(rows.size, bool),
        }
        cols_out["material_id"] = cols_out["label"].copy()
        if keep.all():  # still air over still surfaces: every impact enters its surface
            return cols_out
        return {k: v[keep] for k, v in cols_out.items()}


#: Uniform variates drawn per rain impact (pixel, u, v, time, diameter, LOD, crown life).
_UNIFORMS_PER_IMPACT: int = 7

#: The flux-weighted drop-size quantile function is tabulated at ``u = i / M`` for
#: M = :data:`_DIAMETER_QUANTILE_INTERVALS` (found by index, no search); a draw starts from
#: the linear interpolation between its two nodes, which also bracket it, and is refined by
#: Newton steps that fall back to bisection when they leave the bracket (the upper tail,
#: where the pdf is ~e^-25 of its peak at 1 mm/h, is steep in u). Converged when the step is
#: below :data:`_DIAMETER_TOLERANCE_MM` or the CDF is met to :data:`_CDF_ROUNDING`
#: (measured: |cdf(D) - u| <= 3e-15 from 0.1 to 300 mm/h, tests/impacts/test_impacts_sampling.py).
_DIAMETER_QUANTILE_INTERVALS: int = 4096
_DIAMETER_TOLERANCE_MM: float = 1e-11
_CDF_ROUNDING: float = 16.0 * np.finfo(np.float64).eps  # diameter_cdf rounds to ~5 ulp (1.1e-15)
_DIAMETER_MAX_ITERATIONS: int = 100  # bisection of 5.5 mm to 1e-11 needs 39


def _invert_flux_weighted_cdf(u, d, lo, hi, rain_rate_mm_h: float) -> np.ndarray:
    """``D`` in ``[lo, hi]`` with ``diameter_cdf(D, flux_weighted=True) = u``, all (E,) float64,
    by safeguarded Newton from ``d`` (the bracket must hold the root)."""
    from ..rain.drops import diameter_cdf, diameter_pdf_per_mm

    d, lo, hi = np.array(d, np.float64), np.array(lo, np.float64), np.array(hi, np.float64)
    todo = np.arange(d.size)
    for _ in range(_DIAMETER_MAX_ITERATIONS):
        if todo.size == 0:
            return d
        x, a, b, uu = d[todo], lo[todo], hi[todo], u[todo]
        f = diameter_cdf(x, rain_rate_mm_h, flux_weighted=True) - uu
        a = np.where(f < 0, x, a)
        b = np.where(f < 0, b, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = x - f / diameter_pdf_per_mm(x, rain_rate_mm_h, flux_weighted=True)
        new = np.where((step >= a) & (step <= b), step, 0.5 * (a + b))
        d[todo], lo[todo], hi[todo] = new, a, b
        # done when the step or the bracket is below the tolerance, or the CDF is met to its
        # rounding (in the flat upper tail D is ill-conditioned, the probability is not)
        moving = (np.abs(new - x) > _DIAMETER_TOLERANCE_MM) & (b - a > _DIAMETER_TOLERANCE_MM)
        moving &= np.abs(f) > _CDF_ROUNDING
        todo = todo[moving]
    raise ArithmeticError("the drop-size quantile did not converge")  # cannot happen: bisection halves


def _flux_weighted_diameter_table(rain_rate_mm_h: float) -> np.ndarray:
    """(M + 1,) float64: the flux-weighted diameter quantiles [mm] at ``u = i / M``."""
    from ..rain.drops import D_MAX_MM, D_MIN_MM, diameter_cdf

    m = _DIAMETER_QUANTILE_INTERVALS
    d = np.linspace(D_MIN_MM, D_MAX_MM, 16 * m + 1)
    u = np.arange(m + 1) / m
    start = np.interp(u, diameter_cdf(d, rain_rate_mm_h, flux_weighted=True), d)
    table = _invert_flux_weighted_cdf(
        u, start, np.full(m + 1, D_MIN_MM), np.full(m + 1, D_MAX_MM), rain_rate_mm_h
    )
    table[0], table[-1] = D_MIN_MM, D_MAX_MM
    return table


def _flux_weighted_diameters_mm(u: np.ndarray, rain_rate_mm_h: float, table: np.ndarray) -> np.ndarray:
    """Drop diameters [mm] of the drops that hit, by inverting the flux-weighted CDF at ``u``.

    Parameters
    ----------
    u : (E,) float64
        Uniform variates in [0, 1).
    rain_rate_mm_h : float
    table : (M + 1,) ndarray
        :func:`_flux_weighted_diameter_table` of the same rate.

    Returns
    -------
    (E,) float64
        ``D`` with ``diameter_cdf(D, flux_weighted=True) = u`` to float64 rounding (one uniform
        per drop, where :func:`~compositor.rain.drops.sample_diameters_mm`'s rejection draws
        a variable number, which does not vectorise across tiles).
    """
    m = table.size - 1
    x = u * m
    i = np.minimum(x.astype(np.int64), m - 1)
    lo, hi = table[i], table[i + 1]
    return _invert_flux_weighted_cdf(u, lo + (x - i) * (hi - lo), lo, hi, rain_rate_mm_h)


def _empty_columns() -> dict:
    return {
        "time_s": np.zeros(0),
        "position_cam_m": np.zeros((0, 3)),
        "pixel_xy": np.zeros((0, 2)),
        "label": np.zeros(0, np.int32),
        "material_id": np.zeros(0, np.int32),
        "normal_cam": np.zeros((0, 3)),
        "fall_direction_cam": np.zeros((0, 3)),
        "impact_speed_m_s": np.zeros(0),
        "drop_diameter_mm": np.zeros(0),
        "lod_uniform": np.zeros(0),
        "crown_life_u": np.zeros(0),
        "is_drip": np.zeros(0, bool),
    }


class DripSources:
    """Regular drips onto image points (see the module docstring).

    Parameters
    ----------
    geometry : SceneGeometry
    drips : sequence of Drip
    fps : float
    seed : int
    material_ids : sequence of int
        Material key of each drip (its named material's key, or the landing pixel's label).
    """

    def __init__(self, geometry, drips, fps: float, seed: int, material_ids):
        from ..rain.drops import terminal_speed_m_s

        self.geometry = geometry
        self.drips = list(drips)
        self.fps = float(fps)
        up = np.asarray(geometry.up_cam, np.float64)
        self.up = up / np.linalg.norm(up)
        h, w = geometry.depth_m.shape
        n = len(self.drips)
        self.pixel_xy = np.array([d.pixel_xy for d in self.drips], np.float64).reshape(n, 2)
        self.cols = np.floor(self.pixel_xy[:, 0]).astype(np.int64)
        self.rows = np.floor(self.pixel_xy[:, 1]).astype(np.int64)
        for i, d in enumerate(self.drips):
            x, y = d.pixel_xy
            if not (0 <= x < w and 0 <= y < h):
                raise SettingsError(f"drip {i} at pixel ({x:g}, {y:g}) is outside the {w}x{h} image")
            if not np.all(np.isfinite(geometry.normals_cam[self.rows[i], self.cols[i]])):
                raise SettingsError(
                    f"drip {i} at pixel ({x:g}, {y:g}) lands where the depth map has no usable surface"
                )
        self.position_cam_m = tangent_plane_points(geometry, self.pixel_xy, self.rows, self.cols)
        normal = geometry.normals_cam[self.rows, self.cols].astype(np.float64).reshape(n, 3)
        self.normal_cam = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
        self.label = np.asarray(geometry.labels)[self.rows, self.cols].astype(np.int32).reshape(n)
        self.material_id = np.asarray(material_ids, np.int32).reshape(n)
        self.diameter_mm = np.array([d.drop_diameter_mm for d in self.drips], np.float64)
        vt = terminal_speed_m_s(self.diameter_mm)
        self.fall_speed_m_s = drop_speed_after_fall_m_s(np.array([d.fall_height_m for d in self.drips]), vt)
        self.period_s = np.array([1.0 / d.rate_hz for d in self.drips], np.float64)
        self.phase_s = np.array(
            [keyed_rng(seed, STREAM_DRIPS, i).random() * self.period_s[i] for i in range(n)], np.float64
        )
        v_surf = np.zeros((n, 3))
        for i in range(n):
            v = geometry.surface_velocity_m_s.get(int(self.label[i]))
            if v is not None:
                v_surf[i] = np.asarray(v, np.float64).reshape(3)
        self.surface_velocity_m_s = v_surf
        self.seed = int(seed)

    def impact_times_s(self, i: int, t0: float, t1: float) -> np.ndarray:
        """Impact times of drip ``i`` in ``[t0, t1)``: ``phase + j * period``."""
        period, phase = self.period_s[i], self.phase_s[i]
        j0 = math.ceil((t0 - phase) / period)
        j1 = math.ceil((t1 - phase) / period)
        return phase + period * np.arange(j0, j1, dtype=np.float64)

    def sample(self, frame: int) -> dict:
        """The drip impacts of one frame as columns (see :class:`Impacts`)."""
        if not self.drips:
            return _empty_columns()
        dt = 1.0 / self.fps
        parts = []
        for i in range(len(self.drips)):
            times = self.impact_times_s(i, frame * dt, (frame + 1) * dt)
            if times.size == 0:
                continue
            k = len(times)
            j = np.rint((times - self.phase_s[i]) / self.period_s[i]).astype(np.int64)
            u = np.array([keyed_rng(self.seed, STREAM_DRIPS, i, int(jj)).random(2) for jj in j]).reshape(k, 2)
            v_rel = -self.fall_speed_m_s[i] * self.up - self.surface_velocity_m_s[i]
            speed = float(np.linalg.norm(v_rel))
            if speed <= 0 or float(np.dot(self.normal_cam[i], v_rel)) >= 0:
                continue
            parts.append(
                {
                    "time_s": times,
                    "position_cam_m": np.repeat(self.position_cam_m[i : i + 1], k, axis=0),
                    "pixel_xy": np.repeat(self.pixel_xy[i : i + 1], k, axis=0),
                    "label": np.full(k, self.label[i], np.int32),
                    "material_id": np.full(k, self.material_id[i], np.int32),
                    "normal_cam": np.repeat(self.normal_cam[i : i + 1], k, axis=0),
                    "fall_direction_cam": np.repeat((v_rel / speed)[None], k, axis=0),
                    "impact_speed_m_s": np.full(k, speed),
                    "drop_diameter_mm": np.full(k, self.diameter_mm[i]),
                    "lod_uniform": u[:, 0],
                    "crown_life_u": u[:, 1],
                    "is_drip": np.ones(k, bool),
                }
            )
        if not parts:
            return _empty_columns()
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
