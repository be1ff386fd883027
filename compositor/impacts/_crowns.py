"""The generic crown of a corona splash (EGSR07 §3.1, §4.2, §6.2, Fig. 5b).

An open cylinder with a cusped rim, standing on the surface along its normal. Its height and
radius are the material's fully-formed crown scaled to the impacting drop (``crown_size_m``,
docs/design.md §5) and grow linearly with time over the crown's life of 10-20 ms (EGSR07 §6.2: "we scale
its height and radius linearly with time"); after its life it is gone (it has broken into the
droplets the splash model emits). Pure numpy: the mesh is triangles in the camera frame.

The crowns of one exposure (:class:`CrownBatch`, :func:`crowns_for_exposure`): which impacts
draw a crown (corona materials at low inclination, level of detail, :func:`crown_selection`,
also what ``--export-splashes`` reports) and their triangles at the sub-frame times.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._constants import WATER_REFRACTIVE_INDEX
from ..optics.dielectric import fresnel_unpolarised
from ._lod import lod_weights

if TYPE_CHECKING:
    from ._impacts import Impacts
    from ._simulator import SplashSimulator

#: Life of a crown [s]: EGSR07 §6.2 "Typically, a crown lasts for 10-20ms"; each crown draws its
#: own life uniformly in this range.
CROWN_LIFE_RANGE_S: tuple[float, float] = (0.010, 0.020)

#: Segments around the crown wall and cusps on its rim (generic model, Fig. 5b shows ~a dozen).
CROWN_SEGMENTS: int = 24
CROWN_CUSPS: int = 12

#: Rim flare: the top of the wall is this much wider than its base (the sheet leans outward,
#: Cossali et al. 1997 side views); and the cusp tips rise this fraction of the height above the rim.
CROWN_RIM_FLARE: float = 0.15
CROWN_CUSP_HEIGHT_FRACTION: float = 0.3

#: Refractive index of the crown's water sheet (air -> water), for its Fresnel reflectance
#: (:func:`sheet_reflectance`); the droplet sprite's own value.
CROWN_SHEET_INDEX: float = WATER_REFRACTIVE_INDEX

#: Crown triangles and their opacity through the compiled :func:`._kernels.crown_sheets`;
#: False takes the numpy reference :func:`crown_sheets_numpy` (the tests compare the two).
_CROWN_KERNEL = True

TRIANGLES_PER_CROWN: int = 2 * CROWN_SEGMENTS + CROWN_CUSPS

#: Smallest fully-grown crown radius drawn [px]. The renderer rasterises triangles by pixel
#: centres, so a smaller crown would light either nothing or a whole pixel; its energy, opacity x
#: wall area (< 2 pi R H x its reflectance < 0.2 px^2 of radiance for <= 20 ms), is left out. The splash's
#: droplets carry its visible energy at such distances.
CROWN_MIN_RADIUS_PX: float = 0.5

#: Fully-grown crown radius [px] from which every crown is drawn; smaller ones (down to
#: ``CROWN_MIN_RADIUS_PX``) are thinned by the splash level-of-detail rule with this threshold:
#: kept with probability clip((R / 2 px)^2, p_min, 1) and drawn with weight 1/p (their opacity
#: scaled), which keeps every crown's expected energy (opacity x wall area). A crown of
#: 60 triangles only a pixel or two wide shows as a few lit pixel centres; on a 1080p street
#: at 25 mm/h nearly all crowns are 0.3-1 px and this thinning draws ~8x fewer of them.
CROWN_LOD_RADIUS_PX: float = 2.0


def _unit_template() -> np.ndarray:
    """Triangles of a unit crown (radius 1, rim height 1) in its local frame (x, y, up=n), (T, 3, 3)."""
    seg = CROWN_SEGMENTS
    ang = 2.0 * np.pi * np.arange(seg + 1) / seg
    base = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=-1)
    flare = 1.0 + CROWN_RIM_FLARE
    top = np.stack([flare * np.cos(ang), flare * np.sin(ang), np.ones_like(ang)], axis=-1)
    tris = []
    for i in range(seg):
        tris.append([base[i], base[i + 1], top[i + 1]])
        tris.append([base[i], top[i + 1], top[i]])
    per = seg // CROWN_CUSPS
    for c in range(CROWN_CUSPS):
        a, b = c * per, (c + 1) * per
        mid = 0.5 * (ang[a] + ang[b])
        r = (1 + CROWN_RIM_FLARE) * (1 + 0.5 * CROWN_RIM_FLARE)
        tip = np.array([r * np.cos(mid), r * np.sin(mid), 1.0 + CROWN_CUSP_HEIGHT_FRACTION])
        tris.append([top[a], top[b], tip])
    return np.asarray(tris, np.float64)


_TEMPLATE = _unit_template()


def crown_scale(age_s: np.ndarray, life_s: np.ndarray) -> np.ndarray:
    """Linear growth factor of a crown at ``age_s``: age/life inside its life, NaN outside."""
    age = np.asarray(age_s, np.float64)
    life = np.asarray(life_s, np.float64)
    return np.where((age >= 0) & (age < life), age / life, np.nan)


def crown_triangles(
    centre_cam_m: np.ndarray,
    normal_cam: np.ndarray,
    azimuth_x_cam: np.ndarray,
    height_m: np.ndarray,
    radius_m: np.ndarray,
) -> np.ndarray:
    """Triangles of crowns of given size, standing on the surface.

    Parameters
    ----------
    centre_cam_m : (K, 3) ndarray
        Impact points [m].
    normal_cam : (K, 3) ndarray
        Unit surface normals (the crown's axis).
    azimuth_x_cam : (K, 3) ndarray
        A unit vector perpendicular to the normal (the crown's local x).
    height_m, radius_m : (K,) ndarray
        Current rim height and base radius [m].

    Returns
    -------
    (K, T, 3, 3) float64
        ``T = TRIANGLES_PER_CROWN`` triangles per crown, vertices in the camera frame [m].
    """
    n = np.asarray(normal_cam, np.float64)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    x = np.asarray(azimuth_x_cam, np.float64)
    y = np.cross(n, x)
    t = _TEMPLATE  # (T, 3, 3)
    r = np.asarray(radius_m, np.float64)[:, None, None]
    h = np.asarray(height_m, np.float64)[:, None, None]
    local_x = t[None, ..., 0] * r
    local_y = t[None, ..., 1] * r
    local_z = t[None, ..., 2] * h
    c = np.asarray(centre_cam_m, np.float64)
    return (
        c[:, None, None, :]
        + local_x[..., None] * x[:, None, None, :]
        + local_y[..., None] * y[:, None, None, :]
        + local_z[..., None] * n[:, None, None, :]
    )


def perpendicular_unit(normal: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Unit vectors perpendicular to ``normal`` (K, 3): ``hint``'s perpendicular part where it has one.

    Where ``hint`` is within ~0.06° of the normal (a head-on impact: the azimuth is free) a fixed
    axis is used instead, so rounding in a nearly vanishing perpendicular part cannot tilt it.
    """
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    h = np.broadcast_to(np.asarray(hint, np.float64), n.shape)
    v = h - np.sum(h * n, axis=-1, keepdims=True) * n
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    alt = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    v = np.where(norm > 1e-3, v, alt)
    v = v - np.sum(v * n, axis=-1, keepdims=True) * n  # exactly perpendicular to the unit normal
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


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


def crown_weights(simulator: SplashSimulator, radius_px: np.ndarray, uniform: np.ndarray) -> np.ndarray:
    """Level-of-detail weight of crowns of fully-grown radius ``radius_px`` (0: not drawn).

    The splash rule (:mod:`compositor.impacts._lod`) with threshold ``CROWN_LOD_RADIUS_PX``
    and the impact's own uniform variate, so a crown is kept or not in every frame alike.
    """
    sim = simulator
    if not sim.settings.lod:
        return np.ones(radius_px.shape)
    # the splash budget raises the crown threshold by the same factor as the droplets'
    threshold = CROWN_LOD_RADIUS_PX * sim.lod_radius_px / sim.settings.lod_min_radius_px
    return lod_weights(radius_px, uniform, threshold, sim.lod_min_keep_fraction)


def crown_selection(simulator: SplashSimulator, imp: Impacts, depth_m: np.ndarray | None = None):
    """The impacts of ``imp`` whose crowns are drawn: (C,) indices, height and radius [m] of
    the fully grown crown, level-of-detail weight (> 0).

    ``depth_m`` (E,) is each impact's depth in the camera it was sampled in (``_Born.impact_depth_m``;
    default the z of ``imp``'s points, which are then in that camera's frame): a moving camera's
    impacts are in the shot frame, and the crown's level of detail is decided once, at its birth
    frame's distance (a crown lives 10-20 ms, the camera barely moves meanwhile).

    Corona materials below ``settings.crown_max_inclination_deg``; crowns below the
    rasteriser's resolution are not drawn (``CROWN_MIN_RADIUS_PX``), small ones are thinned,
    energy-preserving (``CROWN_LOD_RADIUS_PX``). Also what ``--export-splashes`` reports.
    """
    from ..splash import crown_size_m

    sim = simulator
    # one lookup per material, not per impact (a Python loop over ~15k impacts of each of
    # the ~4 birth frames cost 0.2 s of a 1080p frame)
    ids, where = np.unique(imp.material_id, return_inverse=True)
    forms = [bool(getattr(sim.materials[int(m)], "forms_corona", False)) for m in ids]
    corona = np.array(forms, bool)[where.reshape(-1)]
    sel = np.flatnonzero(corona & (imp.alpha_deg < sim.settings.crown_max_inclination_deg))
    height = np.empty(sel.size)
    radius = np.empty(sel.size)
    for mid in np.unique(imp.material_id[sel]):
        g = imp.material_id[sel] == mid
        h_m, r_m = crown_size_m(
            sim.materials[int(mid)], imp.drop_radius_m[sel][g], imp.impact_speed_m_s[sel][g]
        )
        height[g], radius[g] = h_m, r_m
    z = imp.position_cam_m[sel, 2] if depth_m is None else np.asarray(depth_m)[sel]
    radius_px = sim.geometry.intrinsics.fx * radius / z
    crown_weight = crown_weights(sim, radius_px, imp.lod_uniform[sel])
    big = (radius_px >= CROWN_MIN_RADIUS_PX) & (crown_weight > 0)
    return sel[big], height[big], radius[big], crown_weight[big]


def sheet_reflectance(triangles_cam_m: np.ndarray) -> np.ndarray:
    """Opacity of crown-sheet triangles seen from the camera: the thin sheet's reflectance.

    A crown is a water film ~0.1 mm thick: it absorbs next to nothing and barely displaces what
    is behind it, so what it adds to the picture is the light it reflects, and the background
    shows through the rest. Each triangle is drawn with alpha = the reflectance of a
    non-absorbing slab, ``2 R / (1 + R)`` (the incoherent sum of its two faces' multiple
    reflections), with ``R`` the unpolarised Fresnel reflectance of water at the angle between
    the view ray to the triangle's centroid and its normal: ~0.04 where the wall faces the
    camera, rising toward 1 where it is seen edge-on, so a crown reads as a see-through sheet
    with bright flanks, not as a flat disc. Its radiance (:class:`CrownBatch`) is the
    environment's, which the reflection sends to the camera.

    Parameters
    ----------
    triangles_cam_m : (..., 3, 3) ndarray
        Triangle vertices in the camera frame [m] (camera at the origin).

    Returns
    -------
    (...) float32 ndarray
        Opacity in [0, 1]; 0 for a degenerate triangle (a crown at age 0).
    """
    v = np.asarray(triangles_cam_m, np.float64)
    normal = np.cross(v[..., 1, :] - v[..., 0, :], v[..., 2, :] - v[..., 0, :])
    centroid = v.mean(axis=-2)
    norm = np.linalg.norm(normal, axis=-1) * np.linalg.norm(centroid, axis=-1)
    ok = norm > 0
    cos_i = np.abs(np.einsum("...i,...i->...", normal, centroid)) / np.where(ok, norm, 1.0)
    r = fresnel_unpolarised(cos_i, 1.0, CROWN_SHEET_INDEX)
    return np.where(ok, 2.0 * r / (1.0 + r), 0.0).astype(np.float32)


def crown_sheets_numpy(
    centre_cam_m, normal_cam, azimuth_x_cam, height_m, radius_m, subframe, camera_from_sim
):
    """(C * T, 3, 3) float32 triangles of C crowns in the camera frame and their (C * T,)
    float32 opacity: :func:`crown_triangles`, each crown moved by its sub-frame's camera
    ``camera_from_sim[subframe]`` ((S, 4, 4), None: a static camera), :func:`sheet_reflectance`;
    the numpy reference of :func:`._kernels.crown_sheets`."""
    tris = crown_triangles(centre_cam_m, normal_cam, azimuth_x_cam, height_m, radius_m)
    if camera_from_sim is not None:
        r, t = camera_from_sim[subframe, :3, :3], camera_from_sim[subframe, :3, 3]  # (C, 3, 3), (C, 3)
        tris = np.einsum("cij,ctvj->ctvi", r, tris) + t[:, None, None, :]
    return tris.reshape(-1, 3, 3).astype(np.float32), sheet_reflectance(tris).reshape(-1)


def _compiled_crown_sheets(
    centre_cam_m, normal_cam, azimuth_x_cam, height_m, radius_m, subframe, camera_from_sim
):
    """:func:`crown_sheets_numpy` through the compiled :func:`._kernels.crown_sheets`."""
    from ._kernels import crown_sheets

    if camera_from_sim is None:
        rotation, translation = np.zeros((0, 3, 3)), np.zeros((0, 3))
    else:
        rotation = np.ascontiguousarray(camera_from_sim[:, :3, :3], np.float64)
        translation = np.ascontiguousarray(camera_from_sim[:, :3, 3], np.float64)
    f64 = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
    return crown_sheets(
        _TEMPLATE,
        f64(centre_cam_m),
        f64(normal_cam),
        f64(azimuth_x_cam),
        f64(height_m),
        f64(radius_m),
        np.ascontiguousarray(subframe, np.int64),
        rotation,
        translation,
        float(CROWN_SHEET_INDEX),
    )


def crowns_for_exposure(simulator: SplashSimulator, frame_number: int) -> CrownBatch:
    """Crowns of corona splashes at the sub-frame times of frame ``frame_number``'s exposure.

    Only materials that form a corona, at inclinations below
    ``settings.crown_max_inclination_deg``, with ``settings.crowns``; each crown stands on its
    impact point along the normal, scaled by ``crown_size_m`` to its drop, and grows linearly
    over its 10-20 ms life (EGSR07 §6.2). A crown smaller than ``CROWN_MIN_RADIUS_PX`` on
    screen is not drawn; with ``settings.lod`` one below ``CROWN_LOD_RADIUS_PX`` is thinned
    (kept with probability (R / CROWN_LOD_RADIUS_PX)^2, weight 1/p: energy-preserving), a
    larger one is always drawn with weight 1.

    A moving camera: the crowns stand on their impact points in the shot frame, and each
    sub-frame's triangles go through the camera at that sub-frame time.
    """
    sim = simulator
    k = int(frame_number)
    times = sim.subframe_times_s(k)
    verts, opac, wts, subs = [], [], [], []
    camera_from_sim = None
    if sim.settings.crowns and sim.moving:
        camera_from_sim = np.stack([sim.camera_from_sim(t * sim.fps) for t in times])
    if sim.settings.crowns:
        for f in sim._birth_frames(k, CROWN_LIFE_RANGE_S[1]):
            born = sim._born(f)
            imp = born.impacts
            if not len(imp):
                continue
            # a birth frame's crowns are selected once, at its birth (simulate_births): its
            # crowns are drawn in 1-2 exposures
            sel, height, radius, crown_weight = born.crown
            if sel.size == 0:
                continue
            ages = times[:, None] - imp.time_s[None, sel]
            scale = crown_scale(ages, imp.crown_life_s[None, sel])
            live = np.isfinite(scale)
            if not live.any():
                continue
            si, ci = np.nonzero(live)
            e = sel[ci]
            if born.camera_from_sim_m is None:
                axis_x = perpendicular_unit(imp.normal_cam[e], imp.fall_direction_cam[e])
            else:  # the azimuth chosen in the birth camera, as a static camera chooses it
                r = born.camera_from_sim_m[:3, :3]
                axis_x = perpendicular_unit(imp.normal_cam[e] @ r.T, imp.fall_direction_cam[e] @ r.T) @ r
            sheets = crown_sheets_numpy if not _CROWN_KERNEL else _compiled_crown_sheets
            tris, opacity = sheets(
                imp.position_cam_m[e],
                imp.normal_cam[e],
                axis_x,
                height[ci] * scale[si, ci],
                radius[ci] * scale[si, ci],
                si,
                camera_from_sim,
            )
            verts.append(tris)
            opac.append(opacity)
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
            np.broadcast_to(sim.crown_radiance_rgb, (vertices.shape[0], 3)).copy(),
        )
    return CrownBatch(
        np.zeros((0, 3, 3), np.float32),
        np.zeros(0, np.float32),
        np.zeros(0, np.float32),
        np.zeros(0, np.int32),
        times,
        np.zeros((0, 3), np.float32),
    )
