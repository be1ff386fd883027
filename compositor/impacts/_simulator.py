"""The splash simulator: impacts -> EGSR07 splashes -> droplet flights and crowns, per exposure.

Frame k is a pure function of (geometry, settings, seed, k) (docs/design.md §9): the impacts of any frame
are regenerated from their (seed, frame, tile) key, the splash droplets of a frame's impacts from
(seed, frame, material), so the droplets still flying from impacts of earlier frames are drawn
by regenerating those frames. Consecutive frames reuse a small cache of regenerated frames.

Time convention: frame k's interval is ``[k/fps, (k+1)/fps)``, its shutter opens at ``k/fps`` and
stays open ``exposure_s``; the ``S`` sub-frame times are the midpoints ``k/fps + (s + 1/2)/S
exposure_s``. :class:`SplashSimulator` owns the state (scene, settings, materials, impact fields,
the cache of born frames) and delegates: births and level of detail to :mod:`._births`, the
droplets of an exposure to :mod:`._exposure`, its crowns to :mod:`._crowns`, the particle table
to :mod:`._export`.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from ..errors import SettingsError
from ..gl.batches import DropletBatch
from ._births import _Born, budgeted_lod, event_weights, flight_state, mean_droplet_radius_px, simulate_births
from ._crowns import CrownBatch, crown_selection, crowns_for_exposure
from ._export import ParticleTable, particle_table
from ._exposure import droplets_for_exposure
from ._impacts import DripSources, Impacts, RainImpactField
from ._settings import SplashSettings

#: Material ids given to drips' named materials (mask labels stay below this).
DRIP_MATERIAL_ID_BASE: int = 1_000_000

#: Threads that simulate missing birth frames at once (:meth:`SplashSimulator._prefetch_births`).
_BIRTH_THREADS = 2

#: Birth frames' views (geometry and impact field) a moving camera's simulator keeps. Each birth
#: frame is simulated once and then held in the births cache, so a few suffice (the two prefetch
#: threads and the frame after); a view is rebuilt identically when it was dropped.
_VIEW_CACHE_SIZE = 4


@dataclass(frozen=True)
class CameraMotion:
    """A moving camera, as the splash simulator sees it (world-locked splashes).

    Parameters
    ----------
    geometry_of : callable
        ``geometry_of(frame_number) -> SceneGeometry``: input frame ``frame_number``'s surfaces in
        its own camera frame, with that frame's labels and up vector. Called with input frame
        numbers only (see :meth:`birth_frame`), from up to two threads at once.
    shot_from_camera : callable
        ``shot_from_camera(frame) -> (4, 4)``: the rigid transform from the camera at a
        (fractional) frame number to the shot frame, the track's poses interpolated as for the
        streaks (``Scene.shot_from_camera``).
    frame_numbers : sequence of int
        The input's frame numbers, increasing.
    up_shot : (3,) array_like
        World up in the shot frame (gravity is ``-g up_shot``).
    world_from_shot : (4, 4) array_like
        The shot frame in the track's world frame [m] (what ``--particle-frame world`` writes).
    moves : bool
        False: a static camera whose depth or labels change from frame to frame (a depth or
        mask sequence). Its births are simulated on their own frame's surfaces, as a moving
        camera's are, and kept for the frames after (one simulator for the shot); with no
        motion, ``shot_from_camera`` is the identity and the simulator's outputs are in the
        camera frame, as for a static scene (docs/design.md §9).
    """

    geometry_of: Callable
    shot_from_camera: Callable
    frame_numbers: Sequence[int]
    up_shot: np.ndarray
    world_from_shot: np.ndarray
    moves: bool = True

    def birth_frame(self, frame: int) -> int:
        """The input frame whose depth and pose stand for birth frame ``frame``.

        Assumption (docs/design.md, assumptions): birth frames before the first input frame (the
        warm-up of one droplet lifetime, so that frame 1 already has droplets in flight) have no
        depth of their own; they use the first frame's depth and pose (the ground is static in
        the world, so this only misses what the first frame does not see). Likewise the frame
        after the last, and a frame number missing in a sequence with gaps takes the input frame
        before it.
        """
        numbers = self.frame_numbers
        i = bisect.bisect_right(numbers, int(frame)) - 1
        return int(numbers[max(i, 0)])


@dataclass(frozen=True)
class _BirthView:
    """What the births of one frame are simulated on: its geometry and impact field, in camera b."""

    frame: int  # the input frame it stands for (CameraMotion.birth_frame)
    geometry: object
    rain: RainImpactField
    wind_m_s: np.ndarray  # (3,) in camera b
    shot_from_camera_m: np.ndarray  # (4, 4)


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
    camera : CameraMotion, optional
        A moving camera: world-locked splashes (module docstring). ``geometry`` is then the first
        input frame's, ``wind_m_s`` is in the shot frame, drips' pixels are in the first input
        frame's image, and the level-of-detail budget (:func:`._births.budgeted_lod`) is set on
        the first input frame's geometry (its impacts are a fair sample of a frame's).

    Attributes
    ----------
    lod_radius_px, lod_min_keep_fraction : float
        The scene's level-of-detail threshold [px] and lowest keep probability: the settings'
        values, or what ``settings.max_splashes_per_frame`` makes of them (:func:`._births.budgeted_lod`).
    up_m : (3,) ndarray
        World up in the simulation frame: the geometry's camera frame, or the shot frame of a
        moving camera.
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
        camera: CameraMotion | None = None,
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
        self.camera = camera
        #: A moving camera (world-locked splashes in the shot frame); False for a static one,
        #: also one whose surfaces change per frame (``camera.moves`` False).
        self.moving = camera is not None and camera.moves
        self._labels_with_material = labels_with_material
        wind_cam = self.wind_m_s
        if camera is None:
            self.up_m = np.asarray(geometry.up_cam, np.float64)
        else:
            self.up_m = np.asarray(camera.up_shot, np.float64).reshape(3)
            first = camera.birth_frame(camera.frame_numbers[0])
            self._shot_from_first = np.asarray(camera.shot_from_camera(float(first)), np.float64)
            wind_cam = self._shot_from_first[:3, :3].T @ self.wind_m_s
        self._rain = RainImpactField(
            geometry, self.rain_rate_mm_h, self.fps, wind_cam, self.seed, labels_with_material
        )
        self._drips = DripSources(geometry, drips, self.fps, self.seed, drip_ids)
        self._views: OrderedDict[int, _BirthView] = OrderedDict()
        self._view_lock = threading.Lock()
        self.lod_radius_px, self.lod_min_keep_fraction = budgeted_lod(self)
        self._cache: OrderedDict[int, _Born] = OrderedDict()
        self._cache_size = int(math.ceil(self.settings.max_droplet_age_s * self.fps)) + 4

    # ------------------------------------------------------------------ impacts
    def birth_view(self, frame_number: int) -> _BirthView | None:
        """The geometry, impact field and pose the births of ``frame_number`` are simulated on
        (a moving camera; None for a static one). Cached (:data:`_VIEW_CACHE_SIZE`)."""
        cam = self.camera
        if cam is None:
            return None
        b = cam.birth_frame(int(frame_number))
        with self._view_lock:
            if b in self._views:
                self._views.move_to_end(b)
                return self._views[b]
        geometry = cam.geometry_of(b)
        shot_from_cam = np.asarray(cam.shot_from_camera(float(b)), np.float64)
        wind = shot_from_cam[:3, :3].T @ self.wind_m_s
        rain = RainImpactField(
            geometry, self.rain_rate_mm_h, self.fps, wind, self.seed, self._labels_with_material
        )
        view = _BirthView(b, geometry, rain, wind, shot_from_cam)
        with self._view_lock:
            self._views[b] = view
            while len(self._views) > _VIEW_CACHE_SIZE:
                self._views.popitem(last=False)
        return view

    def camera_from_sim(self, frame: float) -> np.ndarray:
        """(4, 4) rigid transform from the simulation frame to the camera at (fractional)
        ``frame``; the identity for a static camera."""
        if not self.moving:
            return np.eye(4)
        return _rigid_inverse(np.asarray(self.camera.shot_from_camera(float(frame)), np.float64))

    def world_from_camera(self, frame: float) -> np.ndarray | None:
        """(4, 4) the camera at ``frame`` in the track's world frame (None for a static camera)."""
        if not self.moving:
            return None
        shot_from_cam = np.asarray(self.camera.shot_from_camera(float(frame)), np.float64)
        return np.asarray(self.camera.world_from_shot, np.float64) @ shot_from_cam

    def exposure_geometry(self, frame_number: int):
        """The surfaces frame ``frame_number``'s droplets are tested against in its exposure (the
        view test and the last coarse landing step): the frame's own for a static camera whose
        surfaces change (its birth view), else :attr:`geometry` (a moving camera tests the view
        only, :func:`._exposure.exposure_positions_moving`)."""
        if self.camera is None or self.moving:
            return self.geometry
        return self.birth_view(int(frame_number)).geometry

    def impacts_for_frame(self, frame_number: int) -> Impacts:
        """The impacts (rain, then drips) in frame ``frame_number``'s interval, on splashing materials.

        In the camera frame; for a moving camera in the camera frame of the birth view
        (:meth:`birth_view`), where they were sampled on that frame's own depth.
        """
        f = int(frame_number)
        view = self.birth_view(f)
        if view is None:
            impacts = Impacts.from_columns(f, [self._rain.sample(f), self._drips.sample(f)])
        else:
            drips = self._drips.sample(f)
            if self.moving and len(drips["time_s"]):  # drips' pixels are in the first input frame's camera
                cam_from_first = _rigid_inverse(view.shot_from_camera_m) @ self._shot_from_first
                drips = _moved_columns(drips, cam_from_first)
            impacts = Impacts.from_columns(f, [view.rain.sample(f), drips])
        ok = np.isin(impacts.material_id, np.fromiter(self.materials, np.int64, len(self.materials)))
        return impacts if ok.all() else impacts.subset(np.flatnonzero(ok))

    def expected_rain_impacts_per_s(self) -> float:
        """Expected rain impacts per second over the whole view."""
        return self._rain.total_rate_per_s()

    def _mean_droplet_radius_px(self, imp: Impacts) -> np.ndarray:
        """(E,) expected projected radius of each impact's splash droplets [px]
        (:func:`._births.mean_droplet_radius_px`)."""
        return mean_droplet_radius_px(self.geometry, imp)

    def _event_weights(self, imp: Impacts) -> np.ndarray:
        """Level-of-detail weight of each impact's splash at the scene's threshold
        :attr:`lod_radius_px` (:func:`._births.event_weights`)."""
        return event_weights(self, imp)

    # ------------------------------------------------------------------ births (cached)
    def _born(self, frame: int) -> _Born:
        """The splashes born in ``frame`` that the level of detail keeps (the drawn ones; the
        thinned ones are never sampled)."""
        if frame in self._cache:
            self._cache.move_to_end(frame)
            return self._cache[frame]
        born = simulate_births(self, frame)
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
            born = list(pool.map(lambda f: simulate_births(self, f), missing))
        for f, b in zip(missing, born, strict=True):
            self._remember(self._cache, f, b)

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
        """Position (and velocity) of droplets of ``born`` at ``ages`` (:func:`._births.flight_state`)."""
        return flight_state(self, born, sel, ages, with_velocity)

    def droplets_for_exposure(self, frame_number: int) -> tuple[DropletBatch, ParticleTable]:
        """Droplets to draw in frame ``frame_number`` and the frame's particle table.

        Returns the frame's :class:`DropletBatch` (positions NaN where a droplet does not exist)
        and :class:`ParticleTable` (empty when ``export_particles`` is False); see
        :func:`._exposure.droplets_for_exposure`.
        """
        return droplets_for_exposure(self, frame_number)

    def particle_table(self, frame_number: int) -> ParticleTable:
        """The drawn splashes' droplets alive in frame ``frame_number``'s interval, with their
        level-of-detail weights and stable ids (:func:`compositor.impacts._export.particle_table`)."""
        return particle_table(self, frame_number)

    def _crown_selection(self, imp: Impacts, depth_m=None):
        """The impacts of ``imp`` whose crowns are drawn (:func:`._crowns.crown_selection`)."""
        return crown_selection(self, imp, depth_m)

    def crowns_for_exposure(self, frame_number: int) -> CrownBatch:
        """Crowns of corona splashes at the sub-frame times of frame ``frame_number``'s exposure.

        Returns a :class:`CrownBatch` (no triangles without ``settings.crowns`` or corona
        materials); see :func:`._crowns.crowns_for_exposure`.
        """
        return crowns_for_exposure(self, frame_number)


def _rigid_inverse(m: np.ndarray) -> np.ndarray:
    """(4, 4) inverse of a camera pose, the full matrix inverse as the streaks take it
    (``FrameRenderer.prepare``): a matchmove's rotations are orthonormal only to its printed
    digits (~1e-6), and a transposed rotation would put births and exposures that far apart."""
    return np.linalg.inv(np.asarray(m, np.float64))


def _moved_columns(cols: dict, m: np.ndarray) -> dict:
    """Impact columns moved by the rigid transform ``m`` (points, normals, directions)."""
    r, t = m[:3, :3], m[:3, 3]
    out = dict(cols)
    out["position_cam_m"] = cols["position_cam_m"] @ r.T + t
    out["normal_cam"] = cols["normal_cam"] @ r.T
    out["fall_direction_cam"] = cols["fall_direction_cam"] @ r.T
    return out


def moved_impacts(imp: Impacts, m: np.ndarray) -> Impacts:
    """``imp`` with its points, normals and fall directions moved by the rigid transform ``m``."""
    r, t = m[:3, :3], m[:3, 3]
    return replace(
        imp,
        position_cam_m=imp.position_cam_m @ r.T + t,
        normal_cam=imp.normal_cam @ r.T,
        fall_direction_cam=imp.fall_direction_cam @ r.T,
    )
