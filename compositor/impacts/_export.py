"""Particle export: every simulated splash droplet per frame, as CSV and as binary PLY point caches.

One row per droplet alive at some time inside the frame's interval ``[k/fps, (k+1)/fps)``, before
any level-of-detail thinning. Its state (position, velocity) is taken at ``time_s``, the later of
the frame's start and the droplet's birth, so droplets born and landed inside one frame appear too.

PLY: ``binary_little_endian 1.0``, one file per frame, one ``vertex`` element with float
``x y z`` (camera frame, m), float ``vx vy vz`` (m/s), float ``radius_m`` and ``pscale`` (the same
radius, the name Houdini uses for point size), int ``frame``, int ``birth_frame``, double ``event``
(exact up to 2^53), int ``droplet``, int ``material_id``, float ``age_s``, double ``time_s``.
Houdini's PLY reader turns every vertex property into a point attribute; Blender's importer reads
the points (x, y, z). The material names of the ids are written as ``comment material <id> <name>``.
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from .._atomic import atomic_write_bytes
from ..errors import InputError, SettingsError

#: CSV column order (DESIGN §10 / issue 5 §6: at least frame, event, droplet, material, x, y, z,
#: vx, vy, vz, radius_m).
CSV_COLUMNS: tuple[str, ...] = (
    "frame",
    "event",
    "birth_frame",
    "droplet",
    "material",
    "material_id",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "radius_m",
    "age_s",
    "time_s",
)

_PLY_PROPERTIES: tuple[tuple[str, str, str], ...] = (
    # (name, PLY type, numpy dtype)
    ("x", "float", "<f4"),
    ("y", "float", "<f4"),
    ("z", "float", "<f4"),
    ("vx", "float", "<f4"),
    ("vy", "float", "<f4"),
    ("vz", "float", "<f4"),
    ("radius_m", "float", "<f4"),
    ("pscale", "float", "<f4"),
    ("frame", "int", "<i4"),
    ("birth_frame", "int", "<i4"),
    ("event", "double", "<f8"),
    ("droplet", "int", "<i4"),
    ("material_id", "int", "<i4"),
    ("age_s", "float", "<f4"),
    ("time_s", "double", "<f8"),
)


@dataclass(frozen=True)
class ParticleTable:
    """The simulated droplets of one frame (before level-of-detail thinning).

    Attributes
    ----------
    frame : int
    event : (M,) int64
        Global impact key: ``birth_frame * EVENT_STRIDE + index of the impact in its frame``.
    birth_frame : (M,) int64
    droplet : (M,) int32
        Index of the droplet inside its splash.
    material_id : (M,) int32
        Material key (the mask label; drips with a named material get their own ids).
    position_cam_m, velocity_m_s : (M, 3) float64
    radius_m, age_s, time_s : (M,) float64
    material_names : dict[int, str]
        Material id -> name.
    """

    frame: int
    event: np.ndarray
    birth_frame: np.ndarray
    droplet: np.ndarray
    material_id: np.ndarray
    position_cam_m: np.ndarray
    velocity_m_s: np.ndarray
    radius_m: np.ndarray
    age_s: np.ndarray
    time_s: np.ndarray
    material_names: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.event.shape[0])

    @classmethod
    def empty(cls, frame: int, material_names: dict | None = None) -> ParticleTable:
        z = np.zeros(0)
        return cls(
            int(frame),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros(0, np.int32),
            np.zeros(0, np.int32),
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            z,
            z.copy(),
            z.copy(),
            dict(material_names or {}),
        )

    def columns(self) -> dict[str, np.ndarray]:
        """The table as named columns (the CSV columns; ``material`` as names)."""
        lookup = self.material_names
        names = np.array([lookup.get(int(m), str(int(m))) for m in self.material_id], dtype=object)
        return {
            "frame": np.full(len(self), self.frame, np.int64),
            "event": self.event,
            "birth_frame": self.birth_frame,
            "droplet": self.droplet,
            "material": names,
            "material_id": self.material_id,
            "x": self.position_cam_m[:, 0],
            "y": self.position_cam_m[:, 1],
            "z": self.position_cam_m[:, 2],
            "vx": self.velocity_m_s[:, 0],
            "vy": self.velocity_m_s[:, 1],
            "vz": self.velocity_m_s[:, 2],
            "radius_m": self.radius_m,
            "age_s": self.age_s,
            "time_s": self.time_s,
        }


def write_particles_csv(path: str | os.PathLike, tables: Iterable[ParticleTable]) -> None:
    """Write particle tables to one CSV file (header + one row per droplet per frame), atomically.

    Floats are written with 9 significant digits (sub-micrometre at the distances of a scene).
    """
    path = os.fspath(path)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for table in tables:
        cols = table.columns()
        as_text = []
        for name in CSV_COLUMNS:
            col = cols[name]
            if col.dtype == object:
                as_text.append([str(v) for v in col])
            elif np.issubdtype(col.dtype, np.integer):
                as_text.append([str(int(v)) for v in col])
            else:
                as_text.append([f"{float(v):.9g}" for v in col])
        writer.writerows(zip(*as_text, strict=True))
    atomic_write_bytes(path, buf.getvalue().encode("utf-8"))


_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%0?(\d*)d")


def frame_path(path_pattern: str, frame: int) -> str:
    """Expand a per-frame path: ``shot.####.ply``, ``shot.%04d.ply`` or ``shot.{frame:04d}.ply``."""
    if "{" in path_pattern:
        try:
            return path_pattern.format(frame=frame)
        except (KeyError, IndexError, ValueError) as exc:
            raise SettingsError(f"particle path pattern {path_pattern!r} is not valid ({exc})") from None
    if _HASHES.search(path_pattern):
        return _HASHES.sub(lambda m: f"{frame:0{len(m.group(0))}d}", path_pattern, count=1)
    if _PRINTF.search(path_pattern):
        return _PRINTF.sub(lambda m: f"{frame:0{m.group(1) or 0}d}", path_pattern, count=1)
    raise SettingsError(
        f"particle path pattern {path_pattern!r} needs a frame number: #### or %04d or {{frame:04d}}"
    )


def ply_bytes(table: ParticleTable) -> bytes:
    """One frame's droplets as a binary little-endian PLY point cloud."""
    dtype = np.dtype([(name, np_type) for name, _, np_type in _PLY_PROPERTIES])
    rec = np.zeros(len(table), dtype)
    rec["x"], rec["y"], rec["z"] = table.position_cam_m.T
    rec["vx"], rec["vy"], rec["vz"] = table.velocity_m_s.T
    rec["radius_m"] = table.radius_m
    rec["pscale"] = table.radius_m
    rec["frame"] = table.frame
    rec["birth_frame"] = table.birth_frame
    rec["event"] = table.event
    rec["droplet"] = table.droplet
    rec["material_id"] = table.material_id
    rec["age_s"] = table.age_s
    rec["time_s"] = table.time_s
    header = ["ply", "format binary_little_endian 1.0", "comment rainify splash droplets, camera frame (m)"]
    for mid, name in sorted(table.material_names.items()):
        header.append(f"comment material {int(mid)} {name}")
    header.append(f"element vertex {len(table)}")
    header += [f"property {ply_type} {name}" for name, ply_type, _ in _PLY_PROPERTIES]
    header.append("end_header")
    return ("\n".join(header) + "\n").encode("ascii") + rec.tobytes()


def write_particles_ply(path_pattern: str | os.PathLike, tables: Iterable[ParticleTable]) -> list[str]:
    """Write one binary PLY per frame (see the module docstring), atomically; returns the paths."""
    pattern = os.fspath(path_pattern)
    written = []
    for table in tables:
        path = frame_path(pattern, table.frame)
        atomic_write_bytes(path, ply_bytes(table))
        written.append(path)
    return written


def read_ply(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], list[str]]:
    """Read back a PLY written by :func:`write_particles_ply` (columns, comment lines)."""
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


def write_particles(path: str | os.PathLike, tables: Iterable[ParticleTable]) -> list[str]:
    """Write particle tables by file type: ``*.csv`` one CSV file; ``*.ply`` one binary PLY per frame
    (the path must hold a frame number pattern, e.g. ``splash.####.ply``). Returns the paths written."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".csv":
        write_particles_csv(path, tables)
        return [path]
    if ext == ".ply":
        return write_particles_ply(path, tables)
    raise SettingsError(f"--export-particles {path}: unknown particle format '{ext}' (use .csv or .ply)")
