"""The splash droplets drawn in one frame's exposure: their positions at the sub-frame times.

For every frame whose droplets can still be flying, the droplets alive at some sub-frame time
and kept by the level of detail, their (S, K, 3) positions with NaN where a droplet does not
exist (unborn, landed, out of view, or behind the surface in the coarse landing step it lands
in): the compiled pass (:func:`._kernels.exposure_positions`) for drag-free droplets, the numpy
reference otherwise. The functions take the :class:`SplashSimulator` that owns the scene,
settings and the cache of born splashes (:mod:`._births`).

A moving camera (:func:`exposure_positions_moving`): the droplets fly in the shot frame; their
positions at each sub-frame time go through the camera at that time (the track's pose
interpolated over the shutter as for the streaks, so a fast pan smears droplets as it smears
streaks) and are tested against that camera's view; the renderer depth-tests them against the
frame's own depth.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._constants import GRAVITY_M_S2
from ..gl.batches import DropletBatch
from ._ballistics import (
    _GRAZING_COS,
    LANDING_COARSE_STEPS,
    LANDING_STEP_S,
    _surface_table,
    outside_view,
    surface_relation,
)
from ._births import _Born
from ._export import ParticleTable

if TYPE_CHECKING:
    from ._simulator import SplashSimulator

#: Ages before a droplet's landing age in which its sub-frame positions are tested against
#: the surface (:func:`droplets_for_exposure`): one coarse landing step.
_LANDING_WINDOW_S = LANDING_COARSE_STEPS * LANDING_STEP_S

#: Drag-free droplets' exposure positions through the compiled kernel
#: (:func:`._kernels.exposure_positions`); False takes the numpy reference (the tests compare
#: the two).
_EXPOSURE_KERNEL = True


def exposure_positions_numpy(
    simulator: SplashSimulator, born: _Born, weight: np.ndarray, times: np.ndarray, geometry=None
):
    """The drawn droplets of one birth frame (alive at some sub-frame time, kept by the
    level of detail) and their (S, K, 3) float32 positions, NaN where they do not exist:
    the numpy reference of :func:`._kernels.exposure_positions` (and the drag path), tested
    against ``geometry`` (default ``simulator.geometry``)."""
    geometry = simulator.geometry if geometry is None else geometry
    ages = times[:, None] - born.birth_s[None, :]
    alive = (ages >= 0) & (ages < born.landing_age_s[None, :])
    sel = np.flatnonzero(alive.any(axis=0) & (weight > 0))
    if not sel.size:
        return sel, np.zeros((times.size, 0, 3), np.float32)
    age_sel = ages[:, sel]
    pos, _ = simulator._state(born, sel, age_sel, with_velocity=False)
    exist = alive[:, sel] & ~outside_view(pos, geometry)
    # The landing search verified every coarse-step age before the coarse step it
    # stopped in, so only the sub-frames of that last step can be behind the
    # surface; elsewhere the renderer's depth test hides the rare droplet that dips
    # behind a thin occluder between two checked ages.
    last_step = exist & (age_sel >= born.landing_age_s[sel] - _LANDING_WINDOW_S)
    sub, drop = np.nonzero(last_step)
    if sub.size:
        behind, _ = surface_relation(pos[sub, drop], geometry)  # all in view
        exist[sub[behind], drop[behind]] = False
    pos[~exist] = np.nan
    return sel, pos.astype(np.float32)


def exposure_positions_kernel(geometry, born: _Born, weight: np.ndarray, times: np.ndarray):
    """:func:`exposure_positions_numpy` for drag-free droplets, one compiled pass."""
    from . import _kernels

    g = geometry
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


def exposure_positions_moving(
    simulator: SplashSimulator,
    born: _Born,
    weight: np.ndarray,
    times: np.ndarray,
    camera_from_sim: np.ndarray,
):
    """:func:`exposure_positions_numpy` for a moving camera: positions in the camera of each
    sub-frame time.

    Parameters
    ----------
    simulator : SplashSimulator
    born : _Born
        In the shot frame.
    weight : (M,) ndarray
        Level-of-detail weight of each droplet's splash.
    times : (S,) ndarray
        Sub-frame times [s].
    camera_from_sim : (S, 4, 4) ndarray
        The camera at each sub-frame time, from the shot frame.

    Returns
    -------
    sel : (K,) int64
        The drawn droplets of ``born``.
    positions : (S, K, 3) float32
        Camera-frame positions at each sub-frame time, NaN where a droplet does not exist
        (unborn, landed, out of that camera's view). The landing search ran on the birth
        frame's surface, so no surface test is repeated here: the renderer's depth test against
        this frame's depth hides a droplet behind what this camera sees (the numpy and kernel
        paths re-test the last coarse landing step against the one geometry, which a moving
        camera would need every birth frame's geometry in memory for).
    """
    ages = times[:, None] - born.birth_s[None, :]
    alive = (ages >= 0) & (ages < born.landing_age_s[None, :])
    sel = np.flatnonzero(alive.any(axis=0) & (weight > 0))
    if not sel.size:
        return sel, np.zeros((times.size, 0, 3), np.float32)
    pos, _ = simulator._state(born, sel, ages[:, sel], with_velocity=False)
    r = camera_from_sim[:, :3, :3]
    t = camera_from_sim[:, :3, 3]
    pos = np.einsum("sij,skj->ski", r, pos) + t[:, None, :]
    exist = alive[:, sel] & ~outside_view(pos, simulator.geometry)
    pos[~exist] = np.nan
    return sel, pos.astype(np.float32)


def droplets_for_exposure(
    simulator: SplashSimulator, frame_number: int
) -> tuple[DropletBatch, ParticleTable]:
    """Droplets to draw in frame ``frame_number`` and the frame's particle table.

    Returns
    -------
    DropletBatch
        Droplets visible at any sub-frame time (after level of detail), positions NaN where
        a droplet does not exist (unborn, landed, out of view, or behind the surface in the
        coarse landing step it lands in).
    ParticleTable
        The drawn splashes' droplets alive in the frame's interval, with their weights
        (``SplashSimulator.particle_table``). Empty when ``export_particles`` is False.
    """
    sim = simulator
    k = int(frame_number)
    times = sim.subframe_times_s(k)
    pos_parts, rad_parts, w_parts, id_parts, num_parts = [], [], [], [], []
    birth_frames = sim._birth_frames(k, sim.settings.max_droplet_age_s)
    sim._prefetch_births(birth_frames)
    moving = sim.moving
    geometry = sim.exposure_geometry(k)
    if moving:
        camera_from_sim = np.stack([sim.camera_from_sim(t * sim.fps) for t in times])
    for f in birth_frames:
        born = sim._born(f)
        if born.event_index.size == 0:
            continue
        # drawn droplets: alive at some sub-frame time, kept by the level of detail
        weight = born.event_weight[born.event_index]
        if moving:
            sel, pos = exposure_positions_moving(sim, born, weight, times, camera_from_sim)
        elif born.drag_per_m is None and _EXPOSURE_KERNEL:
            sel, pos = exposure_positions_kernel(geometry, born, weight, times)
        else:
            sel, pos = exposure_positions_numpy(sim, born, weight, times, geometry)
        if sel.size:
            pos_parts.append(pos)
            rad_parts.append(born.radius_m[sel].astype(np.float32))
            w_parts.append(weight[sel].astype(np.float32))
            id_parts.append(f * (1 << 32) + born.impact_position[born.event_index[sel]])  # (frame, event)
            num_parts.append(born.droplet[sel].astype(np.int64))
    s = times.size
    if pos_parts:
        batch = DropletBatch(
            np.concatenate(pos_parts, axis=1),
            np.concatenate(rad_parts),
            np.concatenate(w_parts),
            np.concatenate(id_parts),
            np.concatenate(num_parts),
        )
    else:
        batch = DropletBatch(
            np.zeros((s, 0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32)
        )
    if sim.export_particles:
        table = sim.particle_table(k)
    else:
        table = ParticleTable.empty(k, sim.material_names)
    return batch, table
