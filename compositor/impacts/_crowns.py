"""The generic crown of a corona splash (EGSR07 §3.1, §4.2, §6.2, Fig. 5b).

An open cylinder with a cusped rim, standing on the surface along its normal. Its height and
radius are the material's fully-formed crown scaled to the impacting drop (``crown_size_m``,
docs/design.md §5) and grow linearly with time over the crown's life of 10-20 ms (EGSR07 §6.2: "we scale
its height and radius linearly with time"); after its life it is gone (it has broken into the
droplets the splash model emits). Pure numpy: the mesh is triangles in the camera frame.
"""

from __future__ import annotations

import numpy as np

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

#: Opacity of the thin water sheet, independent of the radiance (which the renderer's appearance
#: supplies): an assumption — a sheet ~0.1 mm thick is mostly transparent; 0.35 keeps the crown
#: visible but see-through as in EGSR07 Fig. 5b renders.
CROWN_SHEET_OPACITY: float = 0.35

TRIANGLES_PER_CROWN: int = 2 * CROWN_SEGMENTS + CROWN_CUSPS

#: Smallest fully-grown crown radius drawn [px]. The renderer rasterises triangles by pixel
#: centres, so a smaller crown would light either nothing or a whole pixel; its energy, opacity x
#: wall area (< 0.35 x 2 pi R H < 0.2 px^2 of radiance for <= 20 ms), is left out. The splash's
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
