"""The splash simulator: impacts -> EGSR07 splashes -> droplet flights and crowns, per exposure.

Frame k is a pure function of (geometry, settings, seed, k) (docs/design.md §9): the impacts of any frame
are regenerated from their (seed, frame, tile) key, the splash droplets of a frame's impacts from
(seed, frame, material), so the droplets still flying from impacts of earlier frames are drawn
by regenerating those frames. Consecutive frames reuse a small cache of regenerated frames.

Time convention: frame k's interval is ``[k/fps, (k+1)/fps)``, its shutter opens at ``k/fps`` and
stays open ``exposure_s``; the ``S`` sub-frame times are the midpoints ``k/fps + (s + 1/2)/S
exposure_s``. Splash droplets leave with the sampler's velocity relative to the surface plus the
surface's own velocity, from one droplet radius above the impact point along the normal.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .._constants import GRAVITY_M_S2, SPLASH_DROPLET_LOG_SIGMA, SPLASH_DROPLET_MEDIAN_RADIUS_RATIO
from ..errors import SettingsError
from ..gl.batches import DropletBatch
from ._ballistics import (
    _GRAZING_COS,
    LANDING_COARSE_STEPS,
    LANDING_STEP_S,
    _surface_table,
    ballistic_state,
    drag_constant_per_m,
    landing_age_s,
    outside_view,
    surface_relation,
)
from ._crowns import (
    CROWN_LIFE_RANGE_S,
    CROWN_LOD_RADIUS_PX,
    CROWN_MIN_RADIUS_PX,
    CROWN_SHEET_OPACITY,
    TRIANGLES_PER_CROWN,
    crown_scale,
    crown_triangles,
    perpendicular_unit,
)
from ._export import ParticleTable, particle_table
from ._impacts import STREAM_SPLASHES, DripSources, Impacts, RainImpactField, keyed_rng
from ._lod import lod_keep_probability, lod_weights
from ._settings import SplashSettings

#: Material ids given to drips' named materials (mask labels stay below this).
DRIP_MATERIAL_ID_BASE: int = 1_000_000

#: Frames whose rain impacts estimate the kept splashes per frame for the splash budget
#: (``SplashSettings.max_splashes_per_frame``); fixed, so the threshold never depends on which
#: frames a chunk renders.
LOD_BUDGET_FRAMES: tuple[int, ...] = (0, 1, 2, 3)


@dataclass(frozen=True)
class CrownBatch:
    """Crown triangles at the sub-frame times of one exposure.

    The renderer draws the triangles of each sub-frame and averages the S images (EGSR07 §6.2);
    equivalently (additive thin sheets) it draws all triangles at once with opacity
    ``opacity x weight / n_subframes`` (:meth:`frame_opacity`); :meth:`sheets` gives what
    ``Renderer.render_triangles`` takes for that.

    Attributes
    ----------
    vertices_cam_m : (K, 3, 3) float32
        Triangle vertices, camera frame [m].
    opacity : (K,) float32
        Opacity of the water sheet (radiance comes from the renderer's appearance).
    weight : (K,) float32
        Level-of-detail weight of the crown's splash.
    subframe : (K,) int32
        Sub-frame index of each triangle.
    times_s : (S,) float64
        The sub-frame times.
    radiance_rgb : (K, 3) float32
        Scene-linear radiance of each sheet: the simulator's ``crown_radiance_rgb`` (the caller's
        lighting estimate, e.g. the environment's mean radiance), 1 where none was given.
    """

    vertices_cam_m: np.ndarray
    opacity: np.ndarray
    weight: np.ndarray
    subframe: np.ndarray
    times_s: np.ndarray
    radiance_rgb: np.ndarray

    @property
    def n_subframes(self) -> int:
        """S, the number of sub-frame times."""
        return int(self.times_s.shape[0])

    @property
    def n_triangles(self) -> int:
        """K, the number of triangles (0 when no crown is drawn)."""
        return int(self.opacity.shape[0])

    def frame_opacity(self) -> np.ndarray:
        """(K,) opacity of each triangle in the time-averaged frame: opacity x weight / S."""
        return (self.opacity * self.weight / max(self.n_subframes, 1)).astype(np.float32)

    def sheets(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(vertices (K, 3, 3), radiance (K, 3), alpha (K,))`` of the time-averaged frame.

        The arguments of ``Renderer.render_triangles`` (and the ``sheets`` of
        ``Renderer.render_droplets``): the vertices, the radiance and :meth:`frame_opacity`.
        """
        return self.vertices_cam_m, self.radiance_rgb, self.frame_opacity()


@dataclass(frozen=True)
class _Born:
    """The splashes of the impacts of one frame, with their flights."""

    impacts: Impacts
    event_index: np.ndarray  # (M,) index into impacts
    droplet: np.ndarray  # (M,)
    origin_cam_m: np.ndarray  # (M, 3)
    velocity_m_s: np.ndarray  # (M, 3)
    radius_m: np.ndarray  # (M,)
    birth_s: np.ndarray  # (M,)
    landing_age_s: np.ndarray  # (M,)
    drag_per_m: np.ndarray | None  # (M,)
    event_weight: np.ndarray  # (E,)
    n_dropped: int


#: Threads that simulate missing birth frames at once (:meth:`SplashSimulator._prefetch_births`).
_BIRTH_THREADS = 2

#: Ages before a droplet's landing age in which its sub-frame positions are tested against
#: the surface (:meth:`SplashSimulator.droplets_for_exposure`): one coarse landing step.
_LANDING_WINDOW_S = LANDING_COARSE_STEPS * LANDING_STEP_S

#: Drag-free droplets' exposure positions through the compiled kernel
#: (:func:`._kernels.exposure_positions`); False takes the numpy reference (the tests compare
#: the two).
_EXPOSURE_KERNEL = True


class SplashSimulator:
    """Splashes of rain (and drips) on a scene's depth surface (issue 5).

    Parameters
    ----------
    geometry : SceneGeometry
        The visible surfaces, their materials and velocities.
    rain_rate_mm_h : float
        Rain rate [mm/h]; 0 = only drips.
    fps : float
        Frame rate [1/s].
    exposure_s : float
        Shutter-open time per frame [s].
    seed : int
        Seed of every random choice.
    wind_m_s : (3,) array_like, optional
        Wind velocity, camera frame [m/s]; tilts the fall (its horizontal part) and, with
        ``settings.drag and settings.wind_drift``, drifts the droplets.
    settings : SplashSettings
    drips : sequence of Drip
    export_particles : bool
        Return each frame's particle table (``--export-particles``: the drawn splashes' droplets,
        :func:`compositor.impacts._export.particle_table`); False returns empty tables. The drawn
        droplets are the same either way.
    crown_radiance_rgb : (3,) array_like, optional
        Scene-linear radiance given to crown sheets (:class:`CrownBatch`); default 1.

    Attributes
    ----------
    lod_radius_px, lod_min_keep_fraction : float
        The scene's level-of-detail threshold [px] and lowest keep probability: the settings'
        values, or what ``settings.max_splashes_per_frame`` makes of them (:meth:`_budgeted_lod`).
    """

    def __init__(
        self,
        geometry,
        rain_rate_mm_h: float,
        fps: float,
        exposure_s: float,
        *,
        seed: int = 0,
        wind_m_s=None,
        settings: SplashSettings | None = None,
        drips=(),
        export_particles: bool = True,
        crown_radiance_rgb=None,
    ):
        from ..splash import load_material

        for name, value in (("fps", fps), ("exposure", exposure_s)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise SettingsError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(rain_rate_mm_h) and rain_rate_mm_h >= 0):
            raise SettingsError(f"--rain-rate must be >= 0 mm/h, got {rain_rate_mm_h!r}")
        self.geometry = geometry
        self.rain_rate_mm_h = float(rain_rate_mm_h)
        self.fps = float(fps)
        self.exposure_s = float(exposure_s)
        self.seed = int(seed)
        self.export_particles = bool(export_particles)
        rgb = np.ones(3) if crown_radiance_rgb is None else np.asarray(crown_radiance_rgb, np.float64)
        if rgb.shape != (3,) or not np.all(np.isfinite(rgb)) or np.any(rgb < 0):
            raise SettingsError(f"crown radiance must be 3 finite values >= 0, got {crown_radiance_rgb!r}")
        self.crown_radiance_rgb = rgb.astype(np.float32)
        self.settings = settings if settings is not None else SplashSettings()
        self.wind_m_s = np.zeros(3) if wind_m_s is None else np.asarray(wind_m_s, np.float64).reshape(3)
        self.materials: dict[int, object] = {
            int(k): m for k, m in geometry.materials.items() if m is not None
        }
        drip_ids = []
        by_name: dict[str, int] = {}
        for drip in drips:
            if drip.material is None:
                x, y = drip.pixel_xy
                h, w = geometry.depth_m.shape
                inside = 0 <= x < w and 0 <= y < h
                drip_ids.append(int(geometry.labels[int(y), int(x)]) if inside else -1)
                continue
            if drip.material not in by_name:
                by_name[drip.material] = DRIP_MATERIAL_ID_BASE + len(by_name)
                self.materials[by_name[drip.material]] = load_material(drip.material)
            drip_ids.append(by_name[drip.material])
        self.material_names = {k: m.name for k, m in self.materials.items()}
        labels_with_material = {k for k in self.materials if k < DRIP_MATERIAL_ID_BASE}
        self._rain = RainImpactField(
            geometry, self.rain_rate_mm_h, self.fps, self.wind_m_s, self.seed, labels_with_material
        )
        self._drips = DripSources(geometry, drips, self.fps, self.seed, drip_ids)
        self.lod_radius_px, self.lod_min_keep_fraction = self._budgeted_lod()
        self._cache: OrderedDict[int, _Born] = OrderedDict()
        self._cache_size = int(math.ceil(self.settings.max_droplet_age_s * self.fps)) + 4

    # ------------------------------------------------------------------ impacts
    def impacts_for_frame(self, frame_number: int) -> Impacts:
        """The impacts (rain, then drips) in frame ``frame_number``'s interval, on splashing materials."""
        f = int(frame_number)
        impacts = Impacts.from_columns(f, [self._rain.sample(f), self._drips.sample(f)])
        ok = np.isin(impacts.material_id, np.fromiter(self.materials, np.int64, len(self.materials)))
        return impacts if ok.all() else impacts.subset(np.flatnonzero(ok))

    def expected_rain_impacts_per_s(self) -> float:
        """Expected rain impacts per second over the whole view."""
        return float(self._rain.rate_per_s.sum())

    def _mean_droplet_radius_px(self, imp: Impacts) -> np.ndarray:
        """(E,) expected projected radius of each impact's splash droplets [px].

        The mean of the sampler's log-normal, median x exp(sigma^2 / 2), at the impact depth:
        known before sampling, so thinned splashes need not be sampled at all.
        """
        mean_r = (
            SPLASH_DROPLET_MEDIAN_RADIUS_RATIO
            * imp.drop_radius_m
            * math.exp(0.5 * SPLASH_DROPLET_LOG_SIGMA**2)
        )
        return self.geometry.intrinsics.fx * mean_r / imp.position_cam_m[:, 2]

    def _budgeted_lod(self) -> tuple[float, float]:
        """The scene's level-of-detail threshold [px] and lowest keep probability.

        ``settings.lod_min_radius_px`` and ``settings.lod_min_keep_fraction``, unless the
        splashes they keep exceed ``settings.max_splashes_per_frame``. The expected kept
        splashes per frame, ``sum_e clip((r_e / r)^2, p_min, 1)`` over the rain impacts of the
        reference frames :data:`LOD_BUDGET_FRAMES`, decreases with the threshold r toward
        ``p_min`` x impacts; so p_min is then lowered to at most half the budget's share of
        the impacts (the weights 1/p of the thinned far splashes grow: sparser, brighter, the
        same energy), and r is found by bisection.
        A pure function of the scene and settings (not of the frames rendered), so every
        chunk of a farm job uses the same rule.
        """
        r0 = float(self.settings.lod_min_radius_px)
        p_min = float(self.settings.lod_min_keep_fraction)
        budget = self.settings.max_splashes_per_frame
        if budget is None or not self.settings.lod or self.rain_rate_mm_h <= 0:
            return r0, p_min
        radius = np.concatenate(
            [
                self._mean_droplet_radius_px(Impacts.from_columns(f, [self._rain.sample(f)]))
                for f in LOD_BUDGET_FRAMES
            ]
        )
        n_frames = len(LOD_BUDGET_FRAMES)

        def kept_per_frame(r: float, floor: float) -> float:
            return float(lod_keep_probability(radius, r, floor).sum()) / n_frames

        if kept_per_frame(r0, p_min) <= budget:
            return r0, p_min
        # the floor alone keeps p_min x impacts: leave room under the budget for the rest
        p_min = min(p_min, 0.5 * budget / (radius.size / n_frames))
        lo, hi = r0, 2.0 * r0
        while kept_per_frame(hi, p_min) > budget:
            lo, hi = hi, 2.0 * hi
        for _ in range(40):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if kept_per_frame(mid, p_min) > budget else (lo, mid)
        return hi, p_min

    def _born(self, frame: int) -> _Born:
        """The splashes born in ``frame`` that the level of detail keeps (the drawn ones; the
        thinned ones are never sampled)."""
        if frame in self._cache:
            self._cache.move_to_end(frame)
            return self._cache[frame]
        born = self._simulate_births(frame)
        self._remember(self._cache, frame, born)
        return born

    def _remember(self, cache: OrderedDict, frame: int, born: _Born) -> None:
        """Put ``born`` in ``cache`` as the newest entry, dropping the oldest beyond its size."""
        cache[frame] = born
        while len(cache) > self._cache_size:
            cache.popitem(last=False)

    def _prefetch_births(self, frames: range) -> None:
        """Simulate the drawn splashes of the ``frames`` not yet cached, two frames at a time.

        A frame's droplets depend only on its own keyed random streams, so the result is the
        same as one frame after another; the first frame of a render or of a farm chunk needs
        every frame of a droplet lifetime (about 15 at 24 frames/s), which this halves on two
        cores (numpy releases the GIL in its array loops).
        """
        missing = [f for f in frames if f not in self._cache]
        if len(missing) < 2:
            return
        with ThreadPoolExecutor(max_workers=_BIRTH_THREADS, thread_name_prefix="rainify-births") as pool:
            born = list(pool.map(lambda f: self._simulate_births(f), missing))
        for f, b in zip(missing, born, strict=True):
            self._remember(self._cache, f, b)

    def _event_weights(self, imp: Impacts) -> np.ndarray:
        """Level-of-detail weight of each impact's splash (see :mod:`compositor.impacts._lod`),
        at the scene's threshold :attr:`lod_radius_px`."""
        if not self.settings.lod or not len(imp):
            return np.ones(len(imp))
        return lod_weights(
            self._mean_droplet_radius_px(imp),
            imp.lod_uniform,
            self.lod_radius_px,
            self.lod_min_keep_fraction,
        )

    def _sample(self, imp: Impacts, frame: int, events: np.ndarray, stream: int):
        """Splash droplets of the impacts ``events``, one sampler call per material."""
        from ..splash import sample_splashes

        parts = []
        n_dropped = 0
        for mid in np.unique(imp.material_id[events]):
            idx = events[imp.material_id[events] == mid]
            sample = sample_splashes(
                self.materials[int(mid)],
                None,
                keyed_rng(self.seed, STREAM_SPLASHES, frame, int(mid), stream),
                normal=imp.normal_cam[idx],
                fall_direction=imp.fall_direction_cam[idx],
                impact_speed_m_s=imp.impact_speed_m_s[idx],
                drop_radius_m=imp.drop_radius_m[idx],
                density_scale=self.settings.density_scale,
            )
            n_dropped += int(sample.n_dropped)
            parts.append((idx[sample.event], sample.droplet, sample.velocity_m_s, sample.radius_m))
        return parts, n_dropped

    def _simulate_births(self, frame: int) -> _Born:
        imp = self.impacts_for_frame(frame)
        weight = self._event_weights(imp)
        # only the splashes the level of detail keeps are sampled (random stream 0)
        events = np.flatnonzero(weight > 0)
        parts, n_dropped = self._sample(imp, frame, events, 0)
        if parts:
            ev = np.concatenate([p[0] for p in parts])
            order = np.argsort(ev, kind="stable")
            ev = ev[order]
            droplet = np.concatenate([p[1] for p in parts])[order].astype(np.int32)
            vel = np.concatenate([p[2] for p in parts])[order]
            radius = np.concatenate([p[3] for p in parts])[order]
        else:
            ev = np.zeros(0, np.int64)
            droplet = np.zeros(0, np.int32)
            vel = np.zeros((0, 3))
            radius = np.zeros(0)
        v_surf = np.zeros((len(imp), 3))
        for label, v in self.geometry.surface_velocity_m_s.items():
            v_surf[imp.label == label] = np.asarray(v, np.float64).reshape(3)
        vel = vel + v_surf[ev]
        origin = imp.position_cam_m[ev] + imp.normal_cam[ev] * radius[:, None]
        drag = drag_constant_per_m(radius) if self.settings.drag else None
        wind = self.wind_m_s if (self.settings.drag and self.settings.wind_drift) else None
        landing = landing_age_s(
            origin, vel, self.geometry, self.settings.max_droplet_age_s, drag_per_m=drag, wind_m_s=wind
        )
        return _Born(
            impacts=imp,
            event_index=ev,
            droplet=droplet,
            origin_cam_m=origin,
            velocity_m_s=vel,
            radius_m=radius,
            birth_s=imp.time_s[ev],
            landing_age_s=landing,
            drag_per_m=drag,
            event_weight=weight,
            n_dropped=n_dropped,
        )

    # ------------------------------------------------------------------ exposure
    def subframe_times_s(self, frame_number: int) -> np.ndarray:
        """(S,) sub-frame times of frame ``frame_number``'s exposure [s]."""
        s = self.settings.subframes
        return frame_number / self.fps + (np.arange(s) + 0.5) / s * self.exposure_s

    def _birth_frames(self, frame_number: int, lifetime_s: float) -> range:
        k = int(frame_number)
        lo = int(math.floor(k - lifetime_s * self.fps)) - 1
        hi = k + int(math.ceil(self.exposure_s * self.fps))
        return range(lo, hi + 1)

    def _state(self, born: _Born, sel: np.ndarray, ages: np.ndarray, with_velocity: bool = True):
        wind = self.wind_m_s if (self.settings.drag and self.settings.wind_drift) else None
        return ballistic_state(
            born.origin_cam_m[sel],
            born.velocity_m_s[sel],
            ages,
            self.geometry.up_cam,
            drag_per_m=None if born.drag_per_m is None else born.drag_per_m[sel],
            wind_m_s=wind,
            with_velocity=with_velocity,
        )

    def _exposure_positions_numpy(self, born: _Born, weight: np.ndarray, times: np.ndarray):
        """The drawn droplets of one birth frame (alive at some sub-frame time, kept by the
        level of detail) and their (S, K, 3) float32 positions, NaN where they do not exist:
        the numpy reference of :func:`._kernels.exposure_positions` (and the drag path)."""
        ages = times[:, None] - born.birth_s[None, :]
        alive = (ages >= 0) & (ages < born.landing_age_s[None, :])
        sel = np.flatnonzero(alive.any(axis=0) & (weight > 0))
        if not sel.size:
            return sel, np.zeros((times.size, 0, 3), np.float32)
        age_sel = ages[:, sel]
        pos, _ = self._state(born, sel, age_sel, with_velocity=False)
        exist = alive[:, sel] & ~outside_view(pos, self.geometry)
        # The landing search verified every coarse-step age before the coarse step it
        # stopped in, so only the sub-frames of that last step can be behind the
        # surface; elsewhere the renderer's depth test hides the rare droplet that dips
        # behind a thin occluder between two checked ages.
        last_step = exist & (age_sel >= born.landing_age_s[sel] - _LANDING_WINDOW_S)
        sub, drop = np.nonzero(last_step)
        if sub.size:
            behind, _ = surface_relation(pos[sub, drop], self.geometry)  # all in view
            exist[sub[behind], drop[behind]] = False
        pos[~exist] = np.nan
        return sel, pos.astype(np.float32)

    def _exposure_positions_kernel(self, born: _Born, weight: np.ndarray, times: np.ndarray):
        """:meth:`_exposure_positions_numpy` for drag-free droplets, one compiled pass."""
        from . import _kernels

        g = self.geometry
        intr = g.intrinsics
        h, w = g.depth_m.shape
        return _kernels.exposure_positions(
            np.ascontiguousarray(times, np.float64),
            born.birth_s,
            born.landing_age_s,
            np.ascontiguousarray(weight, np.float64),
            np.ascontiguousarray(born.origin_cam_m, np.float64),
            np.ascontiguousarray(born.velocity_m_s, np.float64),
            -GRAVITY_M_S2 * np.asarray(g.up_cam, np.float64),
            float(_LANDING_WINDOW_S),
            float(intr.fx),
            float(intr.fy),
            float(intr.cx),
            float(intr.cy),
            int(w),
            int(h),
            _surface_table(g),
            float(_GRAZING_COS),
        )

    def droplets_for_exposure(self, frame_number: int) -> tuple[DropletBatch, ParticleTable]:
        """Droplets to draw in frame ``frame_number`` and the frame's particle table.

        Returns
        -------
        DropletBatch
            Droplets visible at any sub-frame time (after level of detail), positions NaN where
            a droplet does not exist (unborn, landed, out of view, or behind the surface in the
            coarse landing step it lands in).
        ParticleTable
            The drawn splashes' droplets alive in the frame's interval, with their weights
            (:meth:`particle_table`). Empty when ``export_particles`` is False.
        """
        k = int(frame_number)
        times = self.subframe_times_s(k)
        pos_parts, rad_parts, w_parts, id_parts = [], [], [], []
        birth_frames = self._birth_frames(k, self.settings.max_droplet_age_s)
        self._prefetch_births(birth_frames)
        for f in birth_frames:
            born = self._born(f)
            if born.event_index.size == 0:
                continue
            # drawn droplets: alive at some sub-frame time, kept by the level of detail
            weight = born.event_weight[born.event_index]
            if born.drag_per_m is None and _EXPOSURE_KERNEL:
                sel, pos = self._exposure_positions_kernel(born, weight, times)
            else:
                sel, pos = self._exposure_positions_numpy(born, weight, times)
            if sel.size:
                pos_parts.append(pos)
                rad_parts.append(born.radius_m[sel].astype(np.float32))
                w_parts.append(weight[sel].astype(np.float32))
                id_parts.append(f * (1 << 32) + born.event_index[sel].astype(np.int64))  # (frame, event)
        s = times.size
        if pos_parts:
            batch = DropletBatch(
                np.concatenate(pos_parts, axis=1),
                np.concatenate(rad_parts),
                np.concatenate(w_parts),
                np.concatenate(id_parts),
            )
        else:
            batch = DropletBatch(
                np.zeros((s, 0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32)
            )
        if self.export_particles:
            table = self.particle_table(k)
        else:
            table = ParticleTable.empty(k, self.material_names)
        return batch, table

    def particle_table(self, frame_number: int) -> ParticleTable:
        """The drawn splashes' droplets alive in frame ``frame_number``'s interval, with their
        level-of-detail weights and stable ids (:func:`compositor.impacts._export.particle_table`)."""
        return particle_table(self, frame_number)

    def _crown_weights(self, radius_px: np.ndarray, uniform: np.ndarray) -> np.ndarray:
        """Level-of-detail weight of crowns of fully-grown radius ``radius_px`` (0: not drawn).

        The splash rule (:mod:`compositor.impacts._lod`) with threshold ``CROWN_LOD_RADIUS_PX``
        and the impact's own uniform variate, so a crown is kept or not in every frame alike.
        """
        if not self.settings.lod:
            return np.ones(radius_px.shape)
        # the splash budget raises the crown threshold by the same factor as the droplets'
        threshold = CROWN_LOD_RADIUS_PX * self.lod_radius_px / self.settings.lod_min_radius_px
        return lod_weights(radius_px, uniform, threshold, self.lod_min_keep_fraction)

    def _crown_selection(self, imp: Impacts):
        """The impacts of ``imp`` whose crowns are drawn: (C,) indices, height and radius [m] of
        the fully grown crown, level-of-detail weight (> 0).

        Corona materials below ``settings.crown_max_inclination_deg``; crowns below the
        rasteriser's resolution are not drawn (``CROWN_MIN_RADIUS_PX``), small ones are thinned,
        energy-preserving (``CROWN_LOD_RADIUS_PX``). Also what ``--export-splashes`` reports.
        """
        from ..splash import crown_size_m

        # one lookup per material, not per impact (a Python loop over ~15k impacts of each of
        # the ~4 birth frames cost 0.2 s of a 1080p frame)
        ids, where = np.unique(imp.material_id, return_inverse=True)
        forms = [bool(getattr(self.materials[int(m)], "forms_corona", False)) for m in ids]
        corona = np.array(forms, bool)[where.reshape(-1)]
        sel = np.flatnonzero(corona & (imp.alpha_deg < self.settings.crown_max_inclination_deg))
        height = np.empty(sel.size)
        radius = np.empty(sel.size)
        for mid in np.unique(imp.material_id[sel]):
            g = imp.material_id[sel] == mid
            h_m, r_m = crown_size_m(
                self.materials[int(mid)], imp.drop_radius_m[sel][g], imp.impact_speed_m_s[sel][g]
            )
            height[g], radius[g] = h_m, r_m
        radius_px = self.geometry.intrinsics.fx * radius / imp.position_cam_m[sel, 2]
        crown_weight = self._crown_weights(radius_px, imp.lod_uniform[sel])
        big = (radius_px >= CROWN_MIN_RADIUS_PX) & (crown_weight > 0)
        return sel[big], height[big], radius[big], crown_weight[big]

    def crowns_for_exposure(self, frame_number: int) -> CrownBatch:
        """Crowns of corona splashes at the sub-frame times of frame ``frame_number``'s exposure.

        Only materials that form a corona, at inclinations below
        ``settings.crown_max_inclination_deg``, with ``settings.crowns``; each crown stands on its
        impact point along the normal, scaled by ``crown_size_m`` to its drop, and grows linearly
        over its 10-20 ms life (EGSR07 §6.2). A crown smaller than ``CROWN_MIN_RADIUS_PX`` on
        screen is not drawn; with ``settings.lod`` one below ``CROWN_LOD_RADIUS_PX`` is thinned
        (kept with probability (R / CROWN_LOD_RADIUS_PX)^2, weight 1/p: energy-preserving), a
        larger one is always drawn with weight 1.
        """
        k = int(frame_number)
        times = self.subframe_times_s(k)
        verts, opac, wts, subs = [], [], [], []
        if self.settings.crowns:
            for f in self._birth_frames(k, CROWN_LIFE_RANGE_S[1]):
                born = self._born(f)
                imp = born.impacts
                if not len(imp):
                    continue
                sel, height, radius, crown_weight = self._crown_selection(imp)
                if sel.size == 0:
                    continue
                ages = times[:, None] - imp.time_s[None, sel]
                scale = crown_scale(ages, imp.crown_life_s[None, sel])
                live = np.isfinite(scale)
                if not live.any():
                    continue
                si, ci = np.nonzero(live)
                e = sel[ci]
                axis_x = perpendicular_unit(imp.normal_cam[e], imp.fall_direction_cam[e])
                tris = crown_triangles(
                    imp.position_cam_m[e],
                    imp.normal_cam[e],
                    axis_x,
                    height[ci] * scale[si, ci],
                    radius[ci] * scale[si, ci],
                )
                verts.append(tris.reshape(-1, 3, 3))
                opac.append(np.full(tris.shape[0] * TRIANGLES_PER_CROWN, CROWN_SHEET_OPACITY))
                wts.append(np.repeat(crown_weight[ci], TRIANGLES_PER_CROWN))
                subs.append(np.repeat(si, TRIANGLES_PER_CROWN))
        if verts:
            vertices = np.concatenate(verts).astype(np.float32)
            return CrownBatch(
                vertices,
                np.concatenate(opac).astype(np.float32),
                np.concatenate(wts).astype(np.float32),
                np.concatenate(subs).astype(np.int32),
                times,
                np.broadcast_to(self.crown_radiance_rgb, (vertices.shape[0], 3)).copy(),
            )
        return CrownBatch(
            np.zeros((0, 3, 3), np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.int32),
            times,
            np.zeros((0, 3), np.float32),
        )
