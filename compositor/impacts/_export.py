"""Particle and splash-event export: the render's own splash droplets, streamed frame by frame.

What is exported (issue 18)
---------------------------
* **Particles** (``--export-particles``): the droplets of the splashes the render simulated and
  draws, i.e. those the level of detail kept (``--splash-lod off``: every splash), each with its
  ``weight`` (1 where nothing was thinned, 1/p for a splash kept with probability p) and a
  stable ``id``. One row per droplet alive at some time of the frame's interval
  ``[k/fps, (k+1)/fps)``; its state (position, velocity) at ``time_s``, the later of the
  frame's start and the droplet's birth. The renderer draws those of them that are in view
  while the shutter is open; droplets out of view stay in the export (they exist in the world).
  Thinned splashes are never sampled, so they are not in the export either.
* **Splash events** (``--export-splashes``): one row per kept splash at its impact (the frame
  whose interval holds the impact time), with the number of droplets the model drew for it.

Stable ids
----------
``id`` is a pure function of (birth frame, the droplet's index among the frame's kept droplets),
so the same droplet has the same id in every frame and in every farm chunk:
``id = (birth_frame mod L) * (2^31 // L) + index``, with L the smallest power of two larger
than the number of birth frames a droplet can be alive across (:func:`id_period_frames`). Ids
are unique among the droplets alive at one time (what Houdini's and USD's point matching needs)
and fit a 32-bit ``int`` (PLY has no 64-bit integer type); an id is reused L frames after
its droplet died. The globally unique key is (``event``, ``droplet``).

Frames
------
``camera``: OpenCV camera frame (x right, y down, z forward; docs/design.md §3), metres; with a
moving camera, the camera of the frame the row belongs to (a particle row: the camera at the
frame's start, ``frame / fps``; a splash event: its birth frame's camera).
``world``: a static camera (no track or a static one): up-aligned, right-handed, origin at the
camera centre: y = world up, x = the camera's right made horizontal, z = x x y (points back
toward the viewer, so a level camera looks down -z: the Houdini / USD / OpenGL convention).
Blender is Z-up: import with Forward -Z, Up Y (the default of its importers for Y-up files).
A moving camera (``--camera`` with a track that moves): the track's own world frame, the frame
its poses are given in (its axes, metres after ``--units-per-metre``), so the particles line up
with the matchmoved camera in the DCC; this is the default frame for a moving camera. Each
comment / prim documentation line says which frame the file is in.

Formats
-------
* PLY ``binary_little_endian 1.0``, one file per frame (``p.####.ply``), one ``vertex``
  element. Properties: float ``x y z`` (Houdini: P; Blender: the vertices), float
  ``vx vy vz`` [m/s] (Houdini keeps them as three float attributes: ``v@v = set(f@vx, f@vy,
  f@vz);`` in a wrangle gives v), float ``pscale`` (the droplet's radius [m], Houdini's point
  size for sphere instancing), int ``id``, float ``age`` and ``life`` [s] (Houdini's particle
  attributes: time since birth, and the flight time until the droplet lands or expires),
  float ``weight``, int ``material_id``, int ``frame``, int ``birth_frame``, double ``event``
  (exact up to 2^53), int ``droplet``, double ``time_s``. ``comment material <id> <name>``
  lines name the material ids, ``comment frame camera|world ...`` the axes.
* CSV, one file per frame (``p.####.csv``) or one per shot (``p.csv``): the same columns
  plus ``material`` (the name); written with fixed decimals by a vectorised numpy writer
  (:func:`csv_bytes`).
* USD (``p.usd`` / ``p.usdc`` / ``p.usda``): one ``UsdGeom.Points`` prim ``/rainify/splash_droplets``
  per shot, time-sampled at the frame numbers (``timeCodesPerSecond`` = the frame rate), with
  ``points``, ``velocities``, ``widths`` (2 x radius), ``ids`` and primvars ``weight``, ``age``,
  ``life``, ``material_id``. Assumption: a shot's time samples are held by usd-core until the
  layer is saved at the end of the job (USD layers are written whole); use the per-frame
  PLY/CSV for long heavy shots.

A single file per shot (CSV, USD) is refused for a run that does not render every frame of the
shot (a farm chunk, a resumed job); per-frame patterns write their own frames only.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError, SettingsError

#: Particle columns of the CSV export, in order.
PARTICLE_COLUMNS: tuple[str, ...] = (
    "frame",
    "id",
    "event",
    "droplet",
    "birth_frame",
    "material",
    "material_id",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "pscale",
    "age",
    "life",
    "weight",
    "time_s",
)

#: Splash-event columns of ``--export-splashes`` (issue 18), in order.
SPLASH_COLUMNS: tuple[str, ...] = (
    "frame",
    "event",
    "material",
    "material_id",
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "alpha_deg",
    "drop_radius_m",
    "impact_speed_m_s",
    "droplets",
    "crown",
    "weight",
)

#: Decimals of each float column in the CSV files: micrometres / micro-seconds for positions,
#: speeds and times; nanometres for the droplet and drop radii (10-500 µm droplets).
CSV_DECIMALS: dict[str, int] = {
    "x": 6,
    "y": 6,
    "z": 6,
    "vx": 6,
    "vy": 6,
    "vz": 6,
    "pscale": 9,
    "age": 6,
    "life": 6,
    "weight": 6,
    "time_s": 6,
    "nx": 6,
    "ny": 6,
    "nz": 6,
    "alpha_deg": 4,
    "drop_radius_m": 9,
    "impact_speed_m_s": 6,
}

_PLY_PROPERTIES: tuple[tuple[str, str, str], ...] = (
    # (name, PLY type, numpy dtype)
    ("x", "float", "<f4"),
    ("y", "float", "<f4"),
    ("z", "float", "<f4"),
    ("vx", "float", "<f4"),
    ("vy", "float", "<f4"),
    ("vz", "float", "<f4"),
    ("pscale", "float", "<f4"),
    ("id", "int", "<i4"),
    ("age", "float", "<f4"),
    ("life", "float", "<f4"),
    ("weight", "float", "<f4"),
    ("material_id", "int", "<i4"),
    ("frame", "int", "<i4"),
    ("birth_frame", "int", "<i4"),
    ("event", "double", "<f8"),
    ("droplet", "int", "<i4"),
    ("time_s", "double", "<f8"),
)

#: Frames the positions can be written in (``--particle-frame``).
PARTICLE_FRAMES: tuple[str, ...] = ("camera", "world")

#: File types of ``--export-particles``.
PARTICLE_EXTENSIONS: tuple[str, ...] = (".ply", ".csv", ".usd", ".usdc", ".usda")

_ID_BITS = 31  # PLY int is 32-bit signed


# ---------------------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class ParticleTable:
    """The exported droplets of one frame (see the module docstring).

    Attributes
    ----------
    frame : int
    id : (M,) int64
        Stable id, < 2^31.
    event : (M,) int64
        Global impact key ``birth_frame * EVENT_STRIDE + index of the impact in its frame``.
    droplet : (M,) int32
        Index of the droplet inside its splash.
    birth_frame : (M,) int64
    material_id : (M,) int32
        Material key (the mask label; drips with a named material get their own ids).
    position_cam_m : (M, 3) float64
        Position at ``time_s``, camera frame [m].
    velocity_m_s : (M, 3) float64
        Velocity at ``time_s``, camera frame [m/s].
    radius_m, age_s, life_s, weight, time_s : (M,) float64
        Radius [m], time since birth [s], flight time until landing or expiry [s], level-of-detail
        weight (1/p), and the time of the state [s].
    material_names : dict[int, str]
        Material id -> name.
    world_from_camera_m : (4, 4) float64 or None
        A moving camera: this frame's camera (the one ``position_cam_m`` is in) in the track's
        world frame [m]; None for a static camera.
    """

    frame: int
    id: np.ndarray
    event: np.ndarray
    droplet: np.ndarray
    birth_frame: np.ndarray
    material_id: np.ndarray
    position_cam_m: np.ndarray
    velocity_m_s: np.ndarray
    radius_m: np.ndarray
    age_s: np.ndarray
    life_s: np.ndarray
    weight: np.ndarray
    time_s: np.ndarray
    material_names: dict = field(default_factory=dict)
    world_from_camera_m: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.event.shape[0])

    @classmethod
    def empty(cls, frame: int, material_names: dict | None = None) -> ParticleTable:
        z = np.zeros(0)
        i = np.zeros(0, np.int64)
        return cls(
            int(frame), i, i.copy(), np.zeros(0, np.int32), i.copy(), np.zeros(0, np.int32),
            np.zeros((0, 3)), np.zeros((0, 3)), z, z.copy(), z.copy(), z.copy(), z.copy(),
            dict(material_names or {}),
        )  # fmt: skip


@dataclass(frozen=True)
class SplashEventTable:
    """The kept splashes born in one frame, at their impacts.

    Attributes
    ----------
    frame : int
    event : (E,) int64
    material_id : (E,) int32
    position_cam_m, normal_cam : (E, 3) float64
        Impact point [m] and surface normal, camera frame.
    alpha_deg, drop_radius_m, impact_speed_m_s : (E,) float64
        Inclination of the impact [deg], raindrop radius [m], impact speed [m/s].
    droplets : (E,) int64
        Droplets the splash model drew for the splash (after the sampler's drops of
        directions into the surface).
    crown : (E,) bool
        Whether the render draws a crown for it.
    weight : (E,) float64
        Level-of-detail weight 1/p.
    material_names : dict[int, str]
    world_from_camera_m : (4, 4) float64 or None
        A moving camera: the birth frame's camera (the one the points are in) in the track's
        world frame [m]; None for a static camera.
    """

    frame: int
    event: np.ndarray
    material_id: np.ndarray
    position_cam_m: np.ndarray
    normal_cam: np.ndarray
    alpha_deg: np.ndarray
    drop_radius_m: np.ndarray
    impact_speed_m_s: np.ndarray
    droplets: np.ndarray
    crown: np.ndarray
    weight: np.ndarray
    material_names: dict = field(default_factory=dict)
    world_from_camera_m: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.event.shape[0])

    @classmethod
    def empty(cls, frame: int, material_names: dict | None = None) -> SplashEventTable:
        z = np.zeros(0)
        return cls(
            int(frame), np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, 3)), np.zeros((0, 3)),
            z, z.copy(), z.copy(), np.zeros(0, np.int64), np.zeros(0, bool), z.copy(),
            dict(material_names or {}),
        )  # fmt: skip


def id_period_frames(simulator) -> int:
    """L of the id formula: the smallest power of two above the birth frames of one frame."""
    n = len(simulator._birth_frames(0, simulator.settings.max_droplet_age_s))
    return 1 << int(math.ceil(math.log2(n + 1)))


def particle_table(simulator, frame_number: int) -> ParticleTable:
    """The drawn splashes' droplets alive in frame ``frame_number``'s interval (module docstring).

    Parameters
    ----------
    simulator : SplashSimulator
    frame_number : int
    """
    sim = simulator
    k = int(frame_number)
    t0, t1 = k / sim.fps, (k + 1) / sim.fps
    period = id_period_frames(sim)
    per_frame = (1 << _ID_BITS) // period
    rows = []
    # a moving camera: the droplets fly in the shot frame; rows are in the camera at the frame's start
    cam = sim.camera_from_sim(k) if sim.moving else None
    for f in sim._birth_frames(k, sim.settings.max_droplet_age_s):
        born = sim._born(f)
        end = born.birth_s + born.landing_age_s
        sel = np.flatnonzero((born.birth_s < t1) & (end > t0))
        if sel.size == 0:
            continue
        if born.event_index.size > per_frame:
            raise SettingsError(
                f"--export-particles: frame {f} has {born.event_index.size} splash droplets, more than "
                f"the {per_frame} a 32-bit id holds per frame; lower --splash-density or keep --splash-lod on"
            )
        t_row = np.maximum(t0, born.birth_s[sel])
        age = t_row - born.birth_s[sel]
        p, v = sim._state(born, sel, age[None, :])
        if cam is not None:
            p = p @ cam[:3, :3].T + cam[:3, 3]
            v = v @ cam[:3, :3].T
        ev = born.event_index[sel]
        rows.append(
            (
                (f % period) * per_frame + sel.astype(np.int64),
                born.impacts.event[ev],
                born.droplet[sel],
                np.full(sel.size, f, np.int64),
                born.impacts.material_id[ev],
                p[0],
                v[0],
                born.radius_m[sel],
                age,
                born.landing_age_s[sel],
                born.event_weight[ev],
                t_row,
            )
        )
    if not rows:
        empty = ParticleTable.empty(k, sim.material_names)
        return replace(empty, world_from_camera_m=sim.world_from_camera(k))
    c = [np.concatenate([r[i] for r in rows]) for i in range(len(rows[0]))]
    return ParticleTable(
        frame=k,
        id=c[0].astype(np.int64),
        event=c[1].astype(np.int64),
        droplet=c[2].astype(np.int32),
        birth_frame=c[3],
        material_id=c[4].astype(np.int32),
        position_cam_m=c[5],
        velocity_m_s=c[6],
        radius_m=c[7],
        age_s=c[8],
        life_s=c[9],
        weight=c[10].astype(np.float64),
        time_s=c[11],
        material_names=dict(sim.material_names),
        world_from_camera_m=sim.world_from_camera(k),
    )


def splash_event_table(simulator, frame_number: int) -> SplashEventTable:
    """The kept splashes of the impacts in frame ``frame_number``'s interval (``--export-splashes``).

    Parameters
    ----------
    simulator : SplashSimulator
    frame_number : int
    """
    sim = simulator
    k = int(frame_number)
    born = sim._born(k)
    imp = born.impacts
    kept = np.flatnonzero(born.event_weight > 0)
    # a moving camera: the impacts are in the shot frame; rows are in their birth frame's camera
    world_from_camera = None
    position, normal = imp.position_cam_m, imp.normal_cam
    if born.camera_from_sim_m is not None:
        m = born.camera_from_sim_m
        position = position @ m[:3, :3].T + m[:3, 3]
        normal = normal @ m[:3, :3].T
        world_from_camera = np.asarray(sim.camera.world_from_shot, np.float64) @ np.linalg.inv(m)
    if kept.size == 0:
        return replace(SplashEventTable.empty(k, sim.material_names), world_from_camera_m=world_from_camera)
    droplets = np.bincount(born.event_index, minlength=len(imp)).astype(np.int64)
    crown = np.zeros(len(imp), bool)
    if sim.settings.crowns:
        crown[born.crown[0]] = True
    return SplashEventTable(
        frame=k,
        event=imp.event[kept].astype(np.int64),
        material_id=imp.material_id[kept].astype(np.int32),
        position_cam_m=position[kept],
        normal_cam=normal[kept],
        alpha_deg=imp.alpha_deg[kept],
        drop_radius_m=imp.drop_radius_m[kept],
        impact_speed_m_s=imp.impact_speed_m_s[kept],
        droplets=droplets[kept],
        crown=crown[kept],
        weight=born.event_weight[kept].astype(np.float64),
        material_names=dict(sim.material_names),
        world_from_camera_m=world_from_camera,
    )


# ---------------------------------------------------------------------------------------- frames
def world_rotation(up_cam: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R from the camera frame to the up-aligned world frame: ``p_w = R @ p_cam``.

    Rows: the world axes in camera coordinates (module docstring): x = camera right made
    horizontal, y = up, z = x x y.
    """
    up = np.asarray(up_cam, np.float64)
    up = up / np.linalg.norm(up)
    right = np.array([1.0, 0.0, 0.0])
    x = right - np.dot(right, up) * up
    if np.linalg.norm(x) < 1e-9:  # looking straight along the camera's x axis: use its z
        x = np.array([0.0, 0.0, 1.0]) - up[2] * up
    x = x / np.linalg.norm(x)
    return np.stack([x, up, np.cross(x, up)])


def _vectors(table, frame_space: str, rotation: np.ndarray | None):
    """The table's position, velocity (and normal) in ``frame_space``."""
    names = ("position_cam_m", "velocity_m_s") if isinstance(table, ParticleTable) else (
        "position_cam_m", "normal_cam")  # fmt: skip
    out = [getattr(table, n) for n in names]
    m = getattr(table, "world_from_camera_m", None)
    if frame_space == "world" and m is not None:  # a moving camera: the track's world frame
        r, t = np.asarray(m, np.float64)[:3, :3], np.asarray(m, np.float64)[:3, 3]
        out = [out[0] @ r.T + t, out[1] @ r.T]
    elif frame_space == "world":
        out = [v @ rotation.T for v in out]
    return out


def particle_columns(
    table: ParticleTable, frame_space: str = "camera", rotation=None
) -> dict[str, np.ndarray]:
    """The table as the named export columns (``material`` as material ids; names in the writers)."""
    p, v = _vectors(table, frame_space, rotation)
    n = len(table)
    return {
        "frame": np.full(n, table.frame, np.int64),
        "id": table.id,
        "event": table.event,
        "droplet": table.droplet,
        "birth_frame": table.birth_frame,
        "material": table.material_id,
        "material_id": table.material_id,
        "x": p[:, 0],
        "y": p[:, 1],
        "z": p[:, 2],
        "vx": v[:, 0],
        "vy": v[:, 1],
        "vz": v[:, 2],
        "pscale": table.radius_m,
        "age": table.age_s,
        "life": table.life_s,
        "weight": table.weight,
        "time_s": table.time_s,
    }


def splash_columns(
    table: SplashEventTable, frame_space: str = "camera", rotation=None
) -> dict[str, np.ndarray]:
    p, nrm = _vectors(table, frame_space, rotation)
    return {
        "frame": np.full(len(table), table.frame, np.int64),
        "event": table.event,
        "material": table.material_id,
        "material_id": table.material_id,
        "x": p[:, 0],
        "y": p[:, 1],
        "z": p[:, 2],
        "nx": nrm[:, 0],
        "ny": nrm[:, 1],
        "nz": nrm[:, 2],
        "alpha_deg": table.alpha_deg,
        "drop_radius_m": table.drop_radius_m,
        "impact_speed_m_s": table.impact_speed_m_s,
        "droplets": table.droplets,
        "crown": table.crown.astype(np.int64),
        "weight": table.weight,
    }


# ----------------------------------------------------------------------------------- CSV writer
_NUL, _MINUS, _DOT, _ZERO = 0, ord("-"), ord("."), ord("0")


def _digits(a: np.ndarray) -> np.ndarray:
    """(N, D) ASCII digits of the non-negative int64 ``a``, leading zeros as NUL (one digit kept)."""
    n_digits = max(1, len(str(int(a.max())))) if a.size else 1
    out = np.empty((a.shape[0], n_digits), np.uint8)
    rest = a.copy()
    for j in range(n_digits - 1, -1, -1):
        out[:, j] = rest % 10 + _ZERO
        rest //= 10
    n_used = np.ones(a.shape[0], np.int64)  # digits of each number
    for j in range(1, n_digits):
        n_used += a >= 10**j
    out[np.arange(n_digits)[None, :] < (n_digits - n_used)[:, None]] = _NUL
    return out


def _int_text(v: np.ndarray) -> np.ndarray:
    """(N, W) ASCII of integers, NUL-padded."""
    v = np.asarray(v, np.int64)
    sign = np.where(v < 0, _MINUS, _NUL).astype(np.uint8)[:, None]
    return np.concatenate([sign, _digits(np.abs(v))], axis=1)


def _fixed_text(v: np.ndarray, decimals: int) -> np.ndarray:
    """(N, W) ASCII of floats with ``decimals`` fixed decimals (trailing zeros dropped), NUL-padded."""
    v = np.asarray(v, np.float64)
    if not np.all(np.isfinite(v)):
        raise ValueError("the CSV writer got a non-finite value")
    scale = 10**decimals
    q = np.rint(np.abs(v) * scale).astype(np.int64)
    whole, frac = np.divmod(q, scale)
    sign = np.where((v < 0) & (q > 0), _MINUS, _NUL).astype(np.uint8)[:, None]
    frac_digits = np.empty((v.shape[0], decimals), np.uint8)
    rest = frac.copy()
    for j in range(decimals - 1, -1, -1):
        frac_digits[:, j] = rest % 10 + _ZERO
        rest //= 10
    n_trailing = np.zeros(v.shape[0], np.int64)  # trailing zeros of the decimals
    for j in range(1, decimals + 1):
        n_trailing += frac % 10**j == 0
    trailing = np.arange(decimals)[None, :] >= (decimals - n_trailing)[:, None]
    frac_digits[trailing] = _NUL
    dot = np.where(n_trailing == decimals, _NUL, _DOT).astype(np.uint8)[:, None]
    return np.concatenate([sign, _digits(whole), dot, frac_digits], axis=1)


def _name_text(ids: np.ndarray, names: dict) -> np.ndarray:
    """(N, W) ASCII of the material names of ``ids`` (quoted if they hold a comma or quote)."""
    uniq, inv = np.unique(np.asarray(ids, np.int64), return_inverse=True)
    texts = []
    for u in uniq:
        s = str(names.get(int(u), int(u)))
        if any(c in s for c in ',"\n'):
            s = '"' + s.replace('"', '""') + '"'
        texts.append(s.encode("utf-8"))
    width = max([len(t) for t in texts] + [1])
    table = np.zeros((len(texts), width), np.uint8)
    for i, t in enumerate(texts):
        table[i, : len(t)] = np.frombuffer(t, np.uint8)
    return table[inv.reshape(-1)]


def csv_bytes(columns: dict[str, np.ndarray], order: tuple[str, ...], names: dict) -> bytes:
    """CSV rows (no header) of ``columns`` in ``order``, formatted with numpy only.

    Each column becomes an (N, W) byte matrix (right-aligned, NUL-padded); the matrices are
    joined with commas and newlines and the NULs dropped: no per-value Python formatting.
    Integers are written exactly, floats with :data:`CSV_DECIMALS` fixed decimals, ``material``
    as the material names of its ids.
    """
    n = len(next(iter(columns.values())))
    if n == 0:
        return b""
    parts = []
    comma = np.full((n, 1), ord(","), np.uint8)
    for i, name in enumerate(order):
        col = columns[name]
        if name == "material":
            parts.append(_name_text(col, names))
        elif np.issubdtype(np.asarray(col).dtype, np.integer) or np.asarray(col).dtype == bool:
            parts.append(_int_text(col))
        else:
            parts.append(_fixed_text(col, CSV_DECIMALS[name]))
        parts.append(comma if i + 1 < len(order) else np.full((n, 1), ord("\n"), np.uint8))
    flat = np.concatenate(parts, axis=1).ravel()
    return flat[flat != _NUL].tobytes()


#: Rows formatted at once by the CSV writers (bounds their memory: ~200 bytes per row).
_CSV_CHUNK_ROWS = 65_536


def _write_csv_rows(fh, columns: dict[str, np.ndarray], order: tuple[str, ...], names: dict) -> None:
    n = len(next(iter(columns.values())))
    for start in range(0, n, _CSV_CHUNK_ROWS):
        chunk = {k: v[start : start + _CSV_CHUNK_ROWS] for k, v in columns.items()}
        fh.write(csv_bytes(chunk, order, names))


# ----------------------------------------------------------------------------------- PLY writer
def ply_bytes(table: ParticleTable, frame_space: str = "camera", rotation=None, track_world_up=None) -> bytes:
    """One frame's droplets as a binary little-endian PLY point cloud (module docstring)."""
    cols = particle_columns(table, frame_space, rotation)
    dtype = np.dtype([(name, np_type) for name, _, np_type in _PLY_PROPERTIES])
    rec = np.zeros(len(table), dtype)
    for name, _, _ in _PLY_PROPERTIES:
        rec[name] = cols[name]
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment rainify splash droplets (issue 18): positions [m], velocities [m/s], pscale = radius [m]",
        "comment " + frame_comment(frame_space, track_world_up),
    ]
    for mid, name in sorted(table.material_names.items()):
        header.append(f"comment material {int(mid)} {name}")
    header.append(f"element vertex {len(table)}")
    header += [f"property {ply_type} {name}" for name, ply_type, _ in _PLY_PROPERTIES]
    header.append("end_header")
    return ("\n".join(header) + "\n").encode("ascii") + rec.tobytes()


_FRAME_COMMENT = {
    "camera": "frame camera: OpenCV camera frame, x right, y down, z forward",
    "world": "frame world: y up, x camera right made horizontal, z = x cross y (toward the viewer)",
    "camera-moving": "frame camera: OpenCV camera frame of each row's frame, x right, y down, z forward",
    "world-track": "frame world: the camera track's world frame (its axes, metres), world up {up}",
}


def frame_comment(frame_space: str, track_world_up=None) -> str:
    """The line that says which frame an export's coordinates are in (``track_world_up``: a
    moving camera's world up in its track's world frame; None for a static camera)."""
    if track_world_up is None:
        return _FRAME_COMMENT[frame_space]
    if frame_space == "camera":
        return _FRAME_COMMENT["camera-moving"]
    up = ",".join(f"{float(c):g}" for c in np.asarray(track_world_up, np.float64).reshape(3))
    return _FRAME_COMMENT["world-track"].format(up=up)


def read_ply(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], list[str]]:
    """Read back a binary little-endian PLY written here (columns, comment lines)."""
    path = os.fspath(path)
    with open(path, "rb") as fh:
        data = fh.read()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise InputError(path, "not a PLY file")
    lines = data[:end].decode("ascii").splitlines()
    types = {"float": "<f4", "double": "<f8", "int": "<i4", "uint": "<u4", "uchar": "u1", "short": "<i2"}
    if "format binary_little_endian 1.0" not in lines:
        raise InputError(path, "only binary_little_endian PLY is supported")
    count = 0
    fields = []
    comments = []
    for line in lines:
        parts = line.split()
        if parts[:2] == ["element", "vertex"]:
            count = int(parts[2])
        elif parts and parts[0] == "property":
            fields.append((parts[2], types[parts[1]]))
        elif parts and parts[0] == "comment":
            comments.append(line[len("comment ") :])
    rec = np.frombuffer(data[end + len(b"end_header\n") :], np.dtype(fields), count=count)
    return {name: rec[name] for name, _ in fields}, comments


# ----------------------------------------------------------------------------------- the sinks
def _check_folder(path: str, flag: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(path, f"{flag}: output folder {folder} does not exist")


def _atomic_file(path: str, data_writer) -> None:
    """Write through ``data_writer(fh)`` into a temporary file beside ``path``, then rename."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            data_writer(fh)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def check_export_path(path: str, flag: str) -> None:
    """Raise SettingsError when ``path`` is not a file type ``flag`` writes (before any rendering)."""
    from ..io import is_pattern

    ext = os.path.splitext(path)[1].lower()
    allowed = PARTICLE_EXTENSIONS if flag == "--export-particles" else (".csv",)
    if ext not in allowed:
        raise SettingsError(f"{flag} {path}: unknown file type '{ext}' (use {', '.join(allowed)})")
    if ext == ".ply" and not is_pattern(path):
        raise SettingsError(
            f"{flag} {path}: a PLY holds one frame; give a per-frame pattern such as p.####.ply"
        )
    if ext.startswith(".usd") and is_pattern(path):
        raise SettingsError(f"{flag} {path}: a USD file holds the whole shot; give one file name (p.usd)")


def is_single_file(path: str) -> bool:
    """Whether the export ``path`` is one file for the whole shot (not a per-frame pattern)."""
    from ..io import is_pattern

    return not is_pattern(path)


class ExportSink:
    """Writes one kind of export (particles or splash events) frame by frame.

    Per-frame patterns (``p.####.ply``, ``p.####.csv``) write each frame's file atomically as
    soon as it is rendered; a single CSV streams its rows into a temporary file beside the
    target, renamed into place by :meth:`close`; a USD stage is saved by :meth:`close`.
    :meth:`abort` removes whatever is not finished. Memory is one frame's table (and, for USD,
    the shot's time samples).

    Parameters
    ----------
    path : str
        File or per-frame pattern.
    kind : {"particles", "splashes"}
    frame_space : {"camera", "world"}
    up_cam : (3,) array_like
        World up in camera coordinates (for ``frame_space="world"``).
    fps : float
        Frame rate (USD time codes per second).
    track_world_up : (3,) array_like, optional
        A moving camera: the world up of its track's world frame, in that frame. Its tables carry
        their camera's pose (``world_from_camera_m``), "world" is then the track's world frame,
        and the files say so.
    """

    def __init__(
        self,
        path: str,
        kind: str,
        *,
        frame_space: str = "camera",
        up_cam=(0.0, -1.0, 0.0),
        fps=24.0,
        track_world_up=None,
    ):
        from ..io import parse_pattern

        flag = "--export-particles" if kind == "particles" else "--export-splashes"
        check_export_path(path, flag)
        _check_folder(path, flag)
        self.path = path
        self.kind = kind
        self.frame_space = frame_space
        self.rotation = world_rotation(up_cam)
        self.track_world_up = None if track_world_up is None else np.asarray(track_world_up, np.float64)
        self.fps = float(fps)
        self.order = PARTICLE_COLUMNS if kind == "particles" else SPLASH_COLUMNS
        self.ext = os.path.splitext(path)[1].lower()
        self.pattern = None if is_single_file(path) else parse_pattern(path)
        self.written: list[str] = []
        self._fh = None
        self._tmp = None
        self._stage = None
        if self.pattern is None and self.ext == ".csv":
            folder = os.path.dirname(os.path.abspath(path))
            fd, self._tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
            self._fh = os.fdopen(fd, "wb")
            self._fh.write((",".join(self.order) + "\n").encode("ascii"))
        elif self.ext.startswith(".usd"):
            self._open_usd()

    def frame_path(self, frame: int) -> str | None:
        """The file of frame ``frame`` (None for a single file)."""
        return None if self.pattern is None else self.pattern.format(frame)

    def _columns(self, table):
        if self.kind == "particles":
            return particle_columns(table, self.frame_space, self.rotation)
        return splash_columns(table, self.frame_space, self.rotation)

    def write(self, table) -> None:
        """Write one frame's table."""
        if self._stage is not None:
            self._usd_frame(table)
            return
        cols = self._columns(table)
        names = table.material_names
        if self._fh is not None:
            _write_csv_rows(self._fh, cols, self.order, names)
            return
        path = self.frame_path(table.frame)
        if self.ext == ".ply":
            data = ply_bytes(table, self.frame_space, self.rotation, self.track_world_up)
            _atomic_file(path, lambda fh: fh.write(data))
        else:

            def write_csv(fh):
                fh.write((",".join(self.order) + "\n").encode("ascii"))
                _write_csv_rows(fh, cols, self.order, names)

            _atomic_file(path, write_csv)
        self.written.append(path)

    def close(self) -> None:
        """Finish a single-file export (rename / save into place)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            os.replace(self._tmp, self.path)
            self._tmp = None
            self.written.append(self.path)
        elif self._stage is not None:
            self._stage.GetRootLayer().Save()
            self._stage = None
            os.replace(self._tmp, self.path)
            self._tmp = None
            self.written.append(self.path)

    def abort(self) -> None:
        """Drop an unfinished single-file export (per-frame files already written are complete)."""
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.close()
            self._fh = None
        self._stage = None
        if self._tmp is not None:
            with contextlib.suppress(OSError):
                os.remove(self._tmp)
            self._tmp = None

    # ------------------------------------------------------------------ USD
    def _open_usd(self) -> None:
        from .._usd import usd_modules

        pxr = usd_modules()
        Usd, UsdGeom, Sdf = pxr.Usd, pxr.UsdGeom, pxr.Sdf

        folder = os.path.dirname(os.path.abspath(self.path))
        # USD picks the format by the extension: keep it on the temporary file
        fd, self._tmp = tempfile.mkstemp(
            prefix=f".{os.path.basename(self.path)}.", suffix=self.ext, dir=folder
        )
        os.close(fd)
        os.remove(self._tmp)
        stage = Usd.Stage.CreateNew(self._tmp)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        up_axis = UsdGeom.Tokens.y
        if self.track_world_up is not None and abs(self.track_world_up[2]) > 0.5:
            up_axis = UsdGeom.Tokens.z  # a Z-up track (USD, matrices): its world is Z-up
        UsdGeom.SetStageUpAxis(stage, up_axis)
        stage.SetTimeCodesPerSecond(self.fps)
        stage.SetFramesPerSecond(self.fps)
        root = UsdGeom.Xform.Define(stage, "/rainify")
        stage.SetDefaultPrim(root.GetPrim())
        points = UsdGeom.Points.Define(stage, "/rainify/splash_droplets")
        points.GetPrim().SetDocumentation(
            "rainify splash droplets (issue 18); " + frame_comment(self.frame_space, self.track_world_up)
            + ("; the camera frame is y-down, so the stage's upAxis Y applies to frame world only"
               if self.frame_space == "camera" else "")
        )  # fmt: skip
        api = UsdGeom.PrimvarsAPI(points.GetPrim())
        self._primvars = {
            "weight": api.CreatePrimvar("weight", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex),
            "age": api.CreatePrimvar("age", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex),
            "life": api.CreatePrimvar("life", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex),
            "material_id": api.CreatePrimvar(
                "material_id", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex
            ),
        }
        self._stage = stage
        self._points = points
        self._vt = pxr.Vt
        self._frames: list[int] = []

    def _usd_frame(self, table: ParticleTable) -> None:
        Vt = self._vt

        k = float(table.frame)
        cols = self._columns(table)
        pos = np.stack([cols["x"], cols["y"], cols["z"]], axis=1).astype(np.float32)
        vel = np.stack([cols["vx"], cols["vy"], cols["vz"]], axis=1).astype(np.float32)
        pts = self._points
        pts.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pos), k)
        pts.GetVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(vel), k)
        pts.GetWidthsAttr().Set(Vt.FloatArray.FromNumpy((2.0 * table.radius_m).astype(np.float32)), k)
        pts.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(table.id.astype(np.int64)), k)
        self._primvars["weight"].Set(Vt.FloatArray.FromNumpy(table.weight.astype(np.float32)), k)
        self._primvars["age"].Set(Vt.FloatArray.FromNumpy(table.age_s.astype(np.float32)), k)
        self._primvars["life"].Set(Vt.FloatArray.FromNumpy(table.life_s.astype(np.float32)), k)
        self._primvars["material_id"].Set(Vt.IntArray.FromNumpy(table.material_id.astype(np.int32)), k)
        self._frames.append(table.frame)
        self._stage.SetStartTimeCode(min(self._frames))
        self._stage.SetEndTimeCode(max(self._frames))
        names = {str(k_): v for k_, v in table.material_names.items()}
        self._points.GetPrim().SetCustomDataByKey("rainify:material_names", names)
