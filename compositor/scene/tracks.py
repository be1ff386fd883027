"""Camera tracks from matchmove tools: per-frame poses in one convention.

Every reader returns a :class:`CameraTrack` whose poses are **world-from-camera** rigid
transforms with rainify's camera axes (OpenCV: x right, y down, z forward; see
:mod:`compositor.scene.camera`) and translations in metres. The world frame is the
track's own, with its up axis recorded in :attr:`CameraTrack.world_up`.

The formats and their conventions (each reader converts from these):

Nuke ``.chan`` (File > Export chan file on a Camera node)
    One line per frame: ``frame tx ty tz rx ry rz [vfov]``. Translations in scene units,
    rotations in degrees, Nuke's default rotation order ZXY (the matrix is
    ``R = Ry @ Rx @ Rz`` on column vectors: roll about z first, then tilt, then pan), world
    y-up, right-handed, the camera looking down its -z with +y up (OpenGL axes). ``vfov``,
    when present, is the vertical field of view in degrees and gives the focal length in
    pixels once the image height is known.
USD (``.usd``, ``.usda``, ``.usdc``), read with usd-core
    The first ``UsdGeom.Camera`` prim, or the one at ``prim_path``. Its local-to-world
    transform is evaluated at each authored time sample (USD matrices act on row vectors:
    they are transposed here), camera axes as in OpenGL (looking down -z, +y up). The
    stage's ``metersPerUnit`` converts to metres and its ``upAxis`` gives the world up.
    The focal length in pixels is ``width * focalLength / horizontalAperture`` (both in the
    same unit, so it cancels).
JSON
    ``{"camera_axes": "opencv" | "opengl", "world_up": [0, 1, 0], "frames": {"1001":
    [[r00, r01, r02, tx], ..., [0, 0, 0, 1]], ...}, "focal_px": {"1001": 1480.0}}``;
    the 4x4 matrices are world-from-camera, row-major (a list of four rows).
    ``camera_axes`` defaults to ``"opencv"`` (COLMAP, OpenCV calibration), ``world_up``
    to ``[0, 1, 0]``; ``focal_px`` is optional.
CSV
    A header ``frame,m00,m01,...,m33[,focal_px]`` then one row per frame: the row-major
    world-from-camera matrix, OpenCV camera axes, world up +y.

All translations are divided by ``units_per_metre`` (``--units-per-metre``; a track in
centimetres has 100).
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, SettingsError

# OpenGL camera axes (x right, y up, looking down -z) to OpenCV's (x right, y down, z
# forward): a rotation of 180 degrees about x. world_from_cv = world_from_gl @ GL_FROM_CV.
GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])

CHAN_COLUMNS = "frame tx ty tz rx ry rz [vfov]"
TRACK_SUFFIXES = (".chan", ".usd", ".usda", ".usdc", ".json", ".csv")


@dataclass(frozen=True)
class CameraTrack:
    """Per-frame camera poses.

    Attributes
    ----------
    frames : (N,) int64
        Frame numbers, increasing.
    world_from_camera : (N, 4, 4) float64
        Rigid transforms from rainify's camera frame (OpenCV axes) to the world [m].
    world_up : (3,) float64
        The world's unit up vector, in world coordinates.
    focal_px : (N,) float64 or None
        Focal length in pixels per frame, where the track gives it.
    source : str
        The file it was read from (for messages).
    """

    frames: np.ndarray
    world_from_camera: np.ndarray
    world_up: np.ndarray
    focal_px: np.ndarray | None = None
    source: str = ""

    def __post_init__(self):
        frames = np.asarray(self.frames)
        if frames.ndim != 1 or frames.size == 0:
            raise InputError(self.source or "camera track", "holds no frames")
        if np.any(np.diff(frames) <= 0):
            raise InputError(self.source or "camera track", "frame numbers must increase")
        m = np.asarray(self.world_from_camera, dtype=np.float64)
        if m.shape != (frames.size, 4, 4) or not np.all(np.isfinite(m)):
            raise InputError(self.source or "camera track", "every pose must be a finite 4x4 matrix")
        r = m[:, :3, :3]
        off = np.abs(np.einsum("nij,nkj->nik", r, r) - np.eye(3)).max(initial=0.0)
        # 1e-4: matchmove exports print 6 significant digits, so an orthonormal rotation
        # comes back orthonormal to about 1e-6 per entry; scale or shear is far above this.
        if off > 1e-4 or np.any(np.linalg.det(r) < 0.0):
            raise InputError(
                self.source or "camera track",
                f"a pose is not a rotation plus translation (|R R^T - I| = {off:.2g}); "
                "scaled or mirrored cameras are not supported",
            )

    def __len__(self) -> int:
        return int(np.asarray(self.frames).size)

    @property
    def is_static(self) -> bool:
        """True when every pose equals the first to 1e-9 m / 1e-9 rad (a locked-off camera)."""
        m = np.asarray(self.world_from_camera)
        return bool(np.abs(m - m[:1]).max() <= 1e-9)

    def pose(self, frame: float) -> np.ndarray:
        """World-from-camera at a (fractional) frame: the shutter samples between frames.

        Translations are interpolated linearly and rotations by spherical linear
        interpolation between the two neighbouring samples; outside the track the end
        pose is held.

        Returns
        -------
        (4, 4) float64
        """
        from scipy.spatial.transform import Rotation, Slerp

        frames = np.asarray(self.frames, dtype=np.float64)
        m = np.asarray(self.world_from_camera)
        if frame <= frames[0]:
            return m[0].copy()
        if frame >= frames[-1]:
            return m[-1].copy()
        i = int(np.searchsorted(frames, frame, side="right")) - 1
        t = (frame - frames[i]) / (frames[i + 1] - frames[i])
        out = np.eye(4)
        out[:3, 3] = (1.0 - t) * m[i, :3, 3] + t * m[i + 1, :3, 3]
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(m[i : i + 2, :3, :3]))
        out[:3, :3] = slerp([t]).as_matrix()[0]
        return out

    def up_in_camera(self, frame: float) -> np.ndarray:
        """The world up vector in the camera frame at ``frame`` (what ``--up`` gives), (3,)."""
        r = self.pose(frame)[:3, :3]
        return r.T @ self.world_up


def read_camera_track(
    path: str | os.PathLike,
    *,
    units_per_metre: float = 1.0,
    image_size: tuple[int, int] | None = None,
    prim_path: str | None = None,
) -> CameraTrack:
    """Read a camera track; the format follows the suffix (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        ``.chan``, ``.usd``/``.usda``/``.usdc``, ``.json`` or ``.csv``.
    units_per_metre : float
        Scene units per metre of the track's translations.
    image_size : (width, height), optional
        The plate's size in pixels; needed to turn a field of view or a film aperture
        into a focal length in pixels (without it ``focal_px`` is None for those formats).
    prim_path : str, optional
        For USD: the camera prim to read (default: the first camera on the stage).
    """
    path = Path(path)
    if not (units_per_metre > 0.0 and math.isfinite(units_per_metre)):
        raise SettingsError(f"--units-per-metre must be a positive number, got {units_per_metre}")
    if not path.is_file():
        raise InputError(path, "camera track not found")
    suffix = path.suffix.lower()
    if suffix == ".chan":
        return _read_chan(path, units_per_metre, image_size)
    if suffix in (".usd", ".usda", ".usdc"):
        return _read_usd(path, units_per_metre, image_size, prim_path)
    if suffix == ".json":
        return _read_json(path, units_per_metre)
    if suffix == ".csv":
        return _read_csv(path, units_per_metre)
    raise InputError(path, f"unknown camera track format {suffix!r}; use one of {', '.join(TRACK_SUFFIXES)}")


def nuke_rotation_zxy(rx_deg: float, ry_deg: float, rz_deg: float) -> np.ndarray:
    """Nuke's rotation for order ZXY: ``Ry @ Rx @ Rz`` (column vectors), (3, 3)."""
    ax, ay, az = np.radians([rx_deg, ry_deg, rz_deg])
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    rot_y = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rot_z = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rot_y @ rot_x @ rot_z


def _read_chan(path: Path, units_per_metre: float, image_size) -> CameraTrack:
    frames, poses, vfovs = [], [], []
    for line_no, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.split()
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputError(
                path, f"line {line_no}: expected numbers 'frame tx ty tz rx ry rz [vfov]'"
            ) from None
        if len(values) not in (7, 8) or not all(math.isfinite(v) for v in values):
            raise InputError(
                path,
                f"line {line_no}: expected 7 or 8 numbers '{CHAN_COLUMNS}', got {len(values)}",
            )
        if values[0] != round(values[0]):
            raise InputError(path, f"line {line_no}: frame {values[0]} is not a whole number")
        world_from_gl = np.eye(4)
        world_from_gl[:3, :3] = nuke_rotation_zxy(values[4], values[5], values[6])
        world_from_gl[:3, 3] = np.array(values[1:4]) / units_per_metre
        frames.append(int(values[0]))
        poses.append(world_from_gl @ GL_FROM_CV)
        vfovs.append(values[7] if len(values) == 8 else None)
    focal = None
    if image_size is not None and vfovs and all(v is not None for v in vfovs):
        if not all(0.0 < v < 180.0 for v in vfovs):
            raise InputError(path, "the vertical field of view must be between 0 and 180 degrees")
        height = image_size[1]
        focal = np.array([0.5 * height / math.tan(math.radians(v) / 2.0) for v in vfovs])
    order = np.argsort(frames)
    return CameraTrack(
        np.asarray(frames, dtype=np.int64)[order],
        np.asarray(poses)[order] if poses else np.zeros((0, 4, 4)),
        np.array([0.0, 1.0, 0.0]),
        None if focal is None else focal[order],
        str(path),
    )


def _read_usd(path: Path, units_per_metre: float, image_size, prim_path) -> CameraTrack:
    try:
        from .._usd import usd_modules

        pxr = usd_modules()
    except ImportError:  # pragma: no cover - usd-core is a declared dependency
        raise InputError(path, "reading USD cameras needs usd-core (pip install usd-core)") from None
    Usd, UsdGeom = pxr.Usd, pxr.UsdGeom
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise InputError(path, "not a USD stage USD can open")
    if prim_path is not None:
        prim = stage.GetPrimAtPath(prim_path)
        if not prim or not prim.IsA(UsdGeom.Camera):
            raise InputError(path, f"no camera at {prim_path}")
    else:
        prim = next((p for p in stage.Traverse() if p.IsA(UsdGeom.Camera)), None)
        if prim is None:
            raise InputError(path, "holds no UsdGeom.Camera")
    camera = UsdGeom.Camera(prim)
    xformable = UsdGeom.Xformable(prim)
    times = sorted(set(xformable.GetTimeSamples()) | set(camera.GetFocalLengthAttr().GetTimeSamples()))
    if not times:  # an unanimated camera: one pose at the stage's start
        times = [stage.GetStartTimeCode()]
    if any(t != round(t) for t in times):
        raise InputError(path, "time samples must fall on whole frames")
    metres_per_unit = UsdGeom.GetStageMetersPerUnit(stage) / units_per_metre
    up = (
        np.array([0.0, 0.0, 1.0])
        if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
        else np.array([0.0, 1.0, 0.0])
    )
    poses, focal = [], []
    for t in times:
        code = Usd.TimeCode(t)
        # USD's Gf matrices act on row vectors (p' = p M): the column-vector matrix is M^T.
        world_from_gl = np.array(xformable.ComputeLocalToWorldTransform(code), dtype=np.float64).T
        world_from_gl[:3, 3] *= metres_per_unit
        poses.append(world_from_gl @ GL_FROM_CV)
        if image_size is not None:
            focal_length = camera.GetFocalLengthAttr().Get(code)
            aperture = camera.GetHorizontalApertureAttr().Get(code)
            if not (focal_length and aperture and focal_length > 0 and aperture > 0):
                raise InputError(path, "the camera's focalLength and horizontalAperture must be positive")
            focal.append(image_size[0] * focal_length / aperture)
    return CameraTrack(
        np.asarray([int(round(t)) for t in times], dtype=np.int64),
        np.asarray(poses),
        up,
        np.asarray(focal) if focal else None,
        str(path),
    )


def _matrices_to_track(path, frames, matrices, axes, up, focal, units_per_metre) -> CameraTrack:
    m = np.asarray(matrices, dtype=np.float64)
    if m.ndim != 3 or m.shape[1:] != (4, 4):
        raise InputError(path, "every pose must be a 4x4 matrix (four rows of four numbers)")
    if np.abs(m[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(initial=0.0) > 1e-9:
        raise InputError(path, "the last row of every pose must be 0 0 0 1")
    m = m.copy()
    m[:, :3, 3] /= units_per_metre
    if axes == "opengl":
        m = m @ GL_FROM_CV
    elif axes != "opencv":
        raise InputError(path, f"camera_axes must be 'opencv' or 'opengl', got {axes!r}")
    up = np.asarray(up, dtype=np.float64).reshape(-1)
    if up.shape != (3,) or not np.all(np.isfinite(up)) or np.linalg.norm(up) == 0.0:
        raise InputError(path, "world_up must be a non-zero vector of three numbers")
    order = np.argsort(frames)
    focal_arr = None
    if focal is not None:
        focal_arr = np.asarray(focal, dtype=np.float64)[order]
        if not np.all(focal_arr > 0.0):
            raise InputError(path, "focal_px must be positive")
    return CameraTrack(
        np.asarray(frames, dtype=np.int64)[order], m[order], up / np.linalg.norm(up), focal_arr, str(path)
    )


def _read_json(path: Path, units_per_metre: float) -> CameraTrack:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("frames"), dict) or not data["frames"]:
        raise InputError(path, 'expected {"frames": {"<frame>": 4x4 matrix, ...}}')
    try:
        items = sorted((int(k), v) for k, v in data["frames"].items())
    except ValueError:
        raise InputError(path, "frame keys must be whole numbers") from None
    focal = None
    if "focal_px" in data:
        try:
            focal = [float(data["focal_px"][str(f)]) for f, _ in items]
        except (KeyError, TypeError, ValueError):
            raise InputError(path, "focal_px must give a number for every frame of 'frames'") from None
    try:
        matrices = np.array([v for _, v in items], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(path, "every pose must be a 4x4 matrix of numbers") from None
    return _matrices_to_track(
        path,
        [f for f, _ in items],
        matrices,
        data.get("camera_axes", "opencv"),
        data.get("world_up", [0.0, 1.0, 0.0]),
        focal,
        units_per_metre,
    )


def _read_csv(path: Path, units_per_metre: float) -> CameraTrack:
    names = ["frame"] + [f"m{i}{j}" for i in range(4) for j in range(4)]
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        missing = [n for n in names if n not in header]
        if missing:
            raise InputError(
                path, f"missing columns {', '.join(missing)} (header: frame,m00,...,m33[,focal_px])"
            )
        frames, matrices, focal = [], [], []
        for row_no, row in enumerate(reader, 2):
            try:
                frames.append(int(row["frame"]))
                matrices.append([float(row[n]) for n in names[1:]])
                if "focal_px" in header:
                    focal.append(float(row["focal_px"]))
            except (TypeError, ValueError):
                raise InputError(path, f"line {row_no}: expected numbers") from None
    if not frames:
        raise InputError(path, "holds no frames")
    return _matrices_to_track(
        path,
        frames,
        np.asarray(matrices).reshape(-1, 4, 4),
        "opencv",
        [0.0, 1.0, 0.0],
        focal if focal else None,
        units_per_metre,
    )
