"""Births: a frame's impacts -> its splashes and their droplets' flights (the :class:`_Born` record).

The splash budget and level of detail (which impacts' splashes are drawn, with what weight),
the EGSR07 sampling of the kept splashes (random stream ``(seed, STREAM_SPLASHES, frame,
material, 0)``), and each droplet's flight: it leaves with the sampler's velocity relative to
the surface plus the surface's own velocity, from one droplet radius above the impact point
along the normal, until the landing search finds where it lands. The functions take the
:class:`SplashSimulator` that owns the scene, settings, materials and caches.

A moving camera: all of this is done in the camera frame of the birth frame's view, on its own
geometry (the landing search against the surface as that frame sees it), with gravity along that
frame's up and the wind in its axes; the record is then moved rigidly into the shot frame
(:func:`simulate_births`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._constants import SPLASH_DROPLET_LOG_SIGMA, SPLASH_DROPLET_MEDIAN_RADIUS_RATIO
from ._ballistics import ballistic_state, drag_constant_per_m, landing_age_s
from ._impacts import STREAM_SPLASHES, Impacts, keyed_rng
from ._lod import lod_keep_probability, lod_weights

if TYPE_CHECKING:
    from ._simulator import SplashSimulator

#: Frames whose rain impacts estimate the kept splashes per frame for the splash budget
#: (``SplashSettings.max_splashes_per_frame``); fixed, so the threshold never depends on which
#: frames a chunk renders.
LOD_BUDGET_FRAMES: tuple[int, ...] = (0, 1, 2, 3)


@dataclass(frozen=True)
class _Born:
    """The splashes of the impacts of one frame, with their flights.

    Points and vectors (``impacts``' too) are in the simulation frame: the camera frame, or the
    shot frame of a moving camera. ``impact_depth_m`` is each impact's depth in the camera it
    was sampled in (the level of detail of its crown), ``camera_from_sim_m`` that camera's
    transform from the simulation frame (None: the identity, a static camera).

    ``impacts`` holds only the frame's impacts whose splashes are drawn (``event_weight > 0``)
    or whose crowns are (``crown``), in their order in the frame: a 1080p frame of the sample
    street at 25 mm/h has ~15,400 impacts, of which the splash budget draws ~100 splashes and
    ~650 crowns, and the cache holds 16 frames (~40 MB of impacts whose droplets are never
    sampled, issue 17's peak memory).
    ``impact_position`` is each kept impact's index among all the frame's impacts (the
    droplets' scatter keys), ``crown`` the frame's :func:`._crowns.crown_selection` on the
    kept impacts (None without ``settings.crowns``).
    """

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
    impact_depth_m: np.ndarray | None = None  # (E,)
    camera_from_sim_m: np.ndarray | None = None  # (4, 4)
    impact_position: np.ndarray | None = None  # (E,) int64
    crown: tuple | None = None  # (C,) index into impacts, height, radius [m], weight


def mean_droplet_radius_px(geometry, imp: Impacts) -> np.ndarray:
    """(E,) expected projected radius of each impact's splash droplets [px].

    The mean of the sampler's log-normal, median x exp(sigma^2 / 2), at the impact depth:
    known before sampling, so thinned splashes need not be sampled at all.
    """
    mean_r = (
        SPLASH_DROPLET_MEDIAN_RADIUS_RATIO * imp.drop_radius_m * math.exp(0.5 * SPLASH_DROPLET_LOG_SIGMA**2)
    )
    return geometry.intrinsics.fx * mean_r / imp.position_cam_m[:, 2]


def budgeted_lod(simulator: SplashSimulator) -> tuple[float, float]:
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
    sim = simulator
    r0 = float(sim.settings.lod_min_radius_px)
    p_min = float(sim.settings.lod_min_keep_fraction)
    budget = sim.settings.max_splashes_per_frame
    if budget is None or not sim.settings.lod or sim.rain_rate_mm_h <= 0:
        return r0, p_min
    radius = np.concatenate(
        [
            mean_droplet_radius_px(sim.geometry, Impacts.from_columns(f, [sim._rain.sample(f)]))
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


def event_weights(simulator: SplashSimulator, imp: Impacts) -> np.ndarray:
    """Level-of-detail weight of each impact's splash (see :mod:`compositor.impacts._lod`),
    at the scene's threshold ``simulator.lod_radius_px``."""
    sim = simulator
    if not sim.settings.lod or not len(imp):
        return np.ones(len(imp))
    return lod_weights(
        mean_droplet_radius_px(sim.geometry, imp),
        imp.lod_uniform,
        sim.lod_radius_px,
        sim.lod_min_keep_fraction,
    )


def drift_wind_m_s(simulator: SplashSimulator) -> np.ndarray | None:
    """The wind the droplets drift in: ``simulator.wind_m_s`` with ``settings.drag and
    settings.wind_drift``, else None."""
    sim = simulator
    return sim.wind_m_s if (sim.settings.drag and sim.settings.wind_drift) else None


def sample_droplets(simulator: SplashSimulator, imp: Impacts, frame: int, events: np.ndarray, stream: int):
    """Splash droplets of the impacts ``events``, one sampler call per material."""
    from ..splash import sample_splashes

    sim = simulator
    parts = []
    n_dropped = 0
    for mid in np.unique(imp.material_id[events]):
        idx = events[imp.material_id[events] == mid]
        sample = sample_splashes(
            sim.materials[int(mid)],
            None,
            keyed_rng(sim.seed, STREAM_SPLASHES, frame, int(mid), stream),
            normal=imp.normal_cam[idx],
            fall_direction=imp.fall_direction_cam[idx],
            impact_speed_m_s=imp.impact_speed_m_s[idx],
            drop_radius_m=imp.drop_radius_m[idx],
            density_scale=sim.settings.density_scale,
        )
        n_dropped += int(sample.n_dropped)
        parts.append((idx[sample.event], sample.droplet, sample.velocity_m_s, sample.radius_m))
    return parts, n_dropped


def simulate_births(simulator: SplashSimulator, frame: int) -> _Born:
    """The splashes born in ``frame`` that the level of detail keeps, with their flights.

    A moving camera: sampled, weighted and landed in the camera frame of the frame's birth view
    (``SplashSimulator.birth_view``: its geometry, up vector and wind), then moved into the
    shot frame with that frame's pose (a rigid motion of the initial states, of gravity and of
    the wind moves the flights with them, so the landing ages hold in the shot frame).
    """
    sim = simulator
    view = sim.birth_view(frame)
    geometry = sim.geometry if view is None else view.geometry
    imp = sim.impacts_for_frame(frame)
    weight = event_weights(sim, imp)
    # only the splashes the level of detail keeps are sampled (random stream 0)
    events = np.flatnonzero(weight > 0)
    parts, n_dropped = sample_droplets(sim, imp, frame, events, 0)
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
    for label, v in geometry.surface_velocity_m_s.items():
        v_surf[imp.label == label] = np.asarray(v, np.float64).reshape(3)
    vel = vel + v_surf[ev]
    origin = imp.position_cam_m[ev] + imp.normal_cam[ev] * radius[:, None]
    drag = drag_constant_per_m(radius) if sim.settings.drag else None
    wind = drift_wind_m_s(sim)
    if view is not None and wind is not None:
        wind = view.wind_m_s
    landing = landing_age_s(
        origin, vel, geometry, sim.settings.max_droplet_age_s, drag_per_m=drag, wind_m_s=wind
    )
    depth = imp.position_cam_m[:, 2].copy()
    # the cache keeps the impacts whose splashes or crowns are drawn (see _Born); the crown
    # selection is made here, on all the frame's impacts, and moved to the kept rows
    crown = None
    rows = events
    if sim.settings.crowns:
        from ._crowns import crown_selection

        crown = crown_selection(sim, imp, depth)
        rows = np.union1d(events, crown[0])
        crown = (np.searchsorted(rows, crown[0]), *crown[1:])
    ev = np.searchsorted(rows, ev)
    imp = imp.subset(rows)
    weight = weight[rows]
    depth = depth[rows]
    camera_from_sim = None
    if view is not None and sim.moving:
        from ._simulator import _rigid_inverse, moved_impacts

        m = view.shot_from_camera_m
        imp = moved_impacts(imp, m)
        origin = origin @ m[:3, :3].T + m[:3, 3]
        vel = vel @ m[:3, :3].T
        camera_from_sim = _rigid_inverse(m)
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
        impact_depth_m=depth,
        camera_from_sim_m=camera_from_sim,
        impact_position=rows.astype(np.int64),
        crown=crown,
    )


def flight_state(
    simulator: SplashSimulator, born: _Born, sel: np.ndarray, ages: np.ndarray, with_velocity: bool = True
):
    """Position (and velocity) of the droplets ``sel`` of ``born`` at ``ages`` after their birth
    (:func:`._ballistics.ballistic_state`, with the simulator's drift wind)."""
    wind = drift_wind_m_s(simulator)
    return ballistic_state(
        born.origin_cam_m[sel],
        born.velocity_m_s[sel],
        ages,
        simulator.up_m,
        drag_per_m=None if born.drag_per_m is None else born.drag_per_m[sel],
        wind_m_s=wind,
        with_velocity=with_velocity,
    )
