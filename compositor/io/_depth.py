"""Depth maps: planar z in metres from EXR channels, 16-bit PNG or .npy (docs/design.md §3).

Holes — NaN, ±inf, values <= 0 and values >= the far limit — become NaN ("no surface":
no splashes, no occlusion) and never raise; only a depth with *no* valid pixel left is
an error, because then the scale or channel is almost certainly wrong.

Beware renderers that write inverse depth (Nuke's ScanlineRender writes 1/z in
``depth.Z`` by default): rainify expects z itself.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError, SettingsError
from ._images import image_info, read_image_raw
from ._paths import check_input_file, one_line
from ._patterns import is_pattern
from ._sequence import find_sequence

#: Channel names tried, in order, when the caller names none (EXR and other float files).
DEPTH_CHANNELS: tuple[str, ...] = ("Z", "depth.Z", "R", "Y")

#: Default far limit [m]: depths at or beyond it are sky.
DEFAULT_FAR_M: float = 1.0e4

DEPTH_KINDS: tuple[str, ...] = ("planar", "radial")


def _check_scale(scale: float | None) -> float | None:
    if scale is None:
        return None
    try:
        s = float(scale)
    except (TypeError, ValueError):
        raise SettingsError(f"--depth-scale must be a positive number, got {scale!r}") from None
    if not np.isfinite(s) or s <= 0:
        raise SettingsError(f"--depth-scale must be a positive number, got {scale!r}")
    return s


def _grey_plane(path: str, pixels: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
    """The one meaningful plane of an integer depth image (grey, or R=G=B)."""
    names = list(channels)
    if pixels.shape[2] == 1 or names[:1] == ["Y"]:
        return pixels[:, :, 0]
    if (
        pixels.shape[2] >= 3
        and np.array_equal(pixels[:, :, 0], pixels[:, :, 1])
        and (np.array_equal(pixels[:, :, 0], pixels[:, :, 2]))
    ):
        return pixels[:, :, 0]
    raise InputError(
        path,
        f"depth image has {pixels.shape[2]} different channels ({', '.join(channels)}); "
        "save it as a single-channel (grey) image or name one with --depth-channel",
    )


def load_depth_values(
    path: str | os.PathLike, *, channel: str | None = None, scale: float | None = None
) -> np.ndarray:
    """The depth values of one file, in metres, before hole handling.

    Parameters
    ----------
    path : str or PathLike
        ``.exr`` (or another float image), 8/16-bit PNG/TIFF, or ``.npy``.
    channel : str, optional
        Channel to read; default the first of Z, depth.Z, R, Y (float images) or the
        grey plane (integer images).
    scale : float, optional
        Metres per stored unit. Required for integer images and integer .npy arrays;
        default 1 for float data (already in metres).

    Returns
    -------
    (H, W) float32
        Depth [m]; may contain NaN/inf/negative values.

    Raises
    ------
    InputError
        Unreadable file, no recognisable channel (lists the ones it has), or an
        integer depth without ``scale``.
    """
    path = os.fspath(path)
    scale = _check_scale(scale)
    if path.lower().endswith(".npy"):
        check_input_file(path, "depth")
        try:
            values = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise InputError(path, f"cannot read depth array: {one_line(exc)}") from None
        if values.ndim == 3 and values.shape[2] == 1:
            values = values[:, :, 0]
        if values.ndim != 2 or not (
            np.issubdtype(values.dtype, np.floating) or np.issubdtype(values.dtype, np.integer)
        ):
            raise InputError(
                path, f"a depth .npy must be a 2-D numeric array (H, W), got {values.dtype} {values.shape}"
            )
        if np.issubdtype(values.dtype, np.integer) and scale is None:
            raise InputError(path, "integer depth needs --depth-scale (metres per unit, e.g. 0.001 for mm)")
        return (values.astype(np.float64) * (scale or 1.0)).astype(np.float32)

    info = image_info(path, what="depth")
    if info.is_float:
        if channel is not None:
            if channel not in info.channels:
                raise InputError(
                    path,
                    f"depth has no channel {channel!r}; it has {', '.join(info.channels)}",
                )
            name = channel
        else:
            name = next((c for c in DEPTH_CHANNELS if c in info.channels), None)
            if name is None:
                raise InputError(
                    path,
                    f"no depth channel found (looked for {', '.join(DEPTH_CHANNELS)}); it has "
                    f"{', '.join(info.channels)}; choose one with --depth-channel",
                )
        plane = read_image_raw(path, channels=[name], what="depth")[:, :, 0]
        plane = plane.astype(np.float32)
        return plane * np.float32(scale) if scale is not None else plane

    bits = {"uint8": 8, "uint16": 16}.get(info.pixel_type, info.pixel_type)
    if scale is None:
        raise InputError(
            path,
            f"a {bits}-bit depth image needs --depth-scale (metres per unit, e.g. 0.001 for millimetres)",
        )
    if channel is not None:
        raw = read_image_raw(path, channels=[channel], what="depth")
        plane = raw[:, :, 0]
    else:
        raw = read_image_raw(path, what="depth")
        plane = _grey_plane(path, raw, info.channels)
    # integer codes are the stored units (not normalised to [0, 1])
    return (plane.astype(np.float64) * scale).astype(np.float32)


def mark_holes(depth_m: np.ndarray, far_m: float = DEFAULT_FAR_M) -> np.ndarray:
    """Depth with every hole set to NaN.

    Parameters
    ----------
    depth_m : (H, W) float
    far_m : float
        Depths >= this are holes (sky).

    Returns
    -------
    (H, W) float32
        NaN where the input is NaN, inf, <= 0 or >= ``far_m``.
    """
    z = np.array(depth_m, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(z) | (z <= 0) | (z >= far_m)
    z[bad] = np.nan
    return z


def radial_to_planar(distance_m: np.ndarray, intrinsics) -> np.ndarray:
    """Convert distance along each pixel's ray to planar z.

    z = r / |K^-1 [x, y, 1]| at the pixel centre (x + 0.5, y + 0.5), docs/design.md §4.

    Parameters
    ----------
    distance_m : (H, W) float
        Distance from the camera centre [m].
    intrinsics : compositor.scene.camera.Intrinsics
        The camera; scaled to the depth's resolution if it has another.

    Returns
    -------
    (H, W) float32
        Planar depth z [m].
    """
    h, w = distance_m.shape
    if (intrinsics.width, intrinsics.height) != (w, h):
        intrinsics = intrinsics.scaled(w, h)
    ray_len = np.linalg.norm(intrinsics.rays(), axis=2)
    return (np.asarray(distance_m, np.float64) / ray_len).astype(np.float32)


def resize_depth_nearest(depth_m: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resample a depth map to ``width`` x ``height`` by nearest pixel centre.

    Nearest sampling never blends a foreground and a background depth into a surface
    that does not exist (as bilinear or area filters would at every depth edge), and
    holes stay holes.

    Parameters
    ----------
    depth_m : (H, W) float
    width, height : int
        Target size in pixels.

    Returns
    -------
    (height, width) float32
    """
    h, w = depth_m.shape
    rows = np.minimum(((np.arange(height) + 0.5) * h / height).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(width) + 0.5) * w / width).astype(np.int64), w - 1)
    return np.ascontiguousarray(np.asarray(depth_m, np.float32)[rows[:, None], cols[None, :]])


class DepthSource:
    """Per-frame planar depth; use :func:`read_depth`.

    Attributes
    ----------
    path : str
        File or pattern.
    width, height : int
    n_frames : int
        1 for a static camera (one file), else the length of the sequence.
    frame_numbers : list of int or None
        Numbers of a sequence's files; None for one file.
    is_static : bool
        One depth for every frame.
    kind : {"planar", "radial"}
    far_m : float

    Notes
    -----
    Frame index ``i`` of the video uses the ``i``-th file of a depth sequence (so the
    numbering of the two sequences may differ). Arrays are returned read-only; the
    static depth is cached, a sequence keeps only its last frame.
    """

    def __init__(
        self,
        path,
        files,
        frame_numbers,
        *,
        channel,
        scale,
        kind,
        far_m,
        intrinsics,
        resize_to=None,
    ):
        self.path = path
        self._resize_to = resize_to
        self._files = files
        self.frame_numbers = frame_numbers
        self.n_frames = len(files)
        self.is_static = frame_numbers is None
        self.kind = kind
        self.far_m = far_m
        self._channel = channel
        self._scale = scale
        self._intrinsics = intrinsics
        # the last two frames: the renderer's thread and the one preparing the next frame ask
        # for neighbouring frames (compositor.pipeline.render)
        self._cache: dict[int, np.ndarray] = {}
        self._native_size: tuple[int, int] | None = None
        first = self._load(0)
        self.height, self.width = first.shape

    def _load(self, file_index: int) -> np.ndarray:
        cached = self._cache.get(file_index)
        if cached is not None:
            return cached
        path = self._files[file_index]
        values = load_depth_values(path, channel=self._channel, scale=self._scale)
        if self._native_size is None:
            self._native_size = values.shape
        elif values.shape != self._native_size:
            raise InputError(
                path,
                f"depth is {values.shape[1]}x{values.shape[0]} but the first depth frame is "
                f"{self._native_size[1]}x{self._native_size[0]}",
            )
        z = mark_holes(values, self.far_m)
        if self.kind == "radial":
            z = mark_holes(radial_to_planar(z, self._intrinsics), self.far_m)
        if self._resize_to is not None and (z.shape[1], z.shape[0]) != self._resize_to:
            z = resize_depth_nearest(z, *self._resize_to)
        if np.isnan(z).all():
            raise InputError(
                path,
                "has no valid depth: every pixel is NaN, inf, <= 0 or >= the far limit "
                f"({self.far_m:g} m); check --depth-scale / --depth-channel",
            )
        z.setflags(write=False)
        self._cache = {i: v for i, v in self._cache.items() if i == file_index - 1} | {file_index: z}
        return z

    def for_index(self, index: int) -> np.ndarray:
        """Planar depth z [m] for video frame index ``index``: (H, W) float32, NaN = hole."""
        if self.is_static:
            return self._load(0)
        i = int(index)
        if not 0 <= i < self.n_frames:
            raise InputError(
                self.path,
                f"the depth sequence has {self.n_frames} frames; frame index {index} is needed",
            )
        return self._load(i)

    def hole_fraction(self, index: int) -> float:
        """Fraction of pixels without depth (NaN) in frame ``index``, in [0, 1)."""
        return float(np.isnan(self.for_index(index)).mean())

    def __repr__(self) -> str:
        what = "static" if self.is_static else f"{self.n_frames} frames"
        return f"DepthSource({self.path!r}, {self.width}x{self.height}, {what}, {self.kind})"


def read_depth(
    path_or_pattern: str | os.PathLike,
    *,
    channel: str | None = None,
    scale: float | None = None,
    kind: str = "planar",
    far_m: float = DEFAULT_FAR_M,
    intrinsics=None,
    resize_to: tuple[int, int] | None = None,
) -> DepthSource:
    """Open a depth map (one file: static camera) or a depth sequence (a pattern).

    Parameters
    ----------
    path_or_pattern : str or PathLike
        ``depth.exr``, ``depth.####.exr``, ``depth.png`` (8/16-bit), ``depth.npy``...
    channel : str, optional
        Channel name (default: the first of Z, depth.Z, R, Y).
    scale : float, optional
        Metres per stored unit; required for integer PNG/TIFF and integer .npy.
    kind : {"planar", "radial"}
        Planar z, or distance along the ray (converted with ``intrinsics``).
    far_m : float
        Depths at or beyond this [m] are holes.
    intrinsics : compositor.scene.camera.Intrinsics, optional
        Needed for ``kind="radial"``.
    resize_to : (int, int), optional
        ``(width, height)`` to resample every depth frame to, by nearest pixel centre
        (for ``--resize-depth``; radial conversion happens before, at the file's size).

    Returns
    -------
    DepthSource

    Raises
    ------
    InputError
        Unreadable file, no depth channel, missing scale, a sequence that matches
        nothing or has gaps, or no valid pixel at all.
    SettingsError
        Bad ``kind``, ``scale`` or ``far_m``, or radial depth without intrinsics.
    """
    if kind not in DEPTH_KINDS:
        raise SettingsError(f"--depth-kind must be one of {', '.join(DEPTH_KINDS)}, got {kind!r}")
    if kind == "radial" and intrinsics is None:
        raise SettingsError("--depth-kind radial needs the camera intrinsics (--fov or --focal-px)")
    try:
        far = float(far_m)
    except (TypeError, ValueError):
        raise SettingsError(f"the depth far limit must be a positive number, got {far_m!r}") from None
    if not far > 0:
        raise SettingsError(f"the depth far limit must be a positive number, got {far_m!r}")
    scale = _check_scale(scale)
    path = os.fspath(path_or_pattern)
    if is_pattern(path) and not os.path.isfile(path):
        frames, files = find_sequence(path, what="depth")
    else:
        check_input_file(path, "depth")
        frames, files = None, [path]
    if resize_to is not None:
        try:
            rw, rh = (int(v) for v in resize_to)
        except (TypeError, ValueError):
            raise SettingsError(f"depth resize size must be (width, height), got {resize_to!r}") from None
        if rw <= 0 or rh <= 0:
            raise SettingsError(f"depth resize size must be positive, got {resize_to!r}")
        resize_to = (rw, rh)
    return DepthSource(
        path,
        files,
        frames,
        channel=channel,
        scale=scale,
        kind=kind,
        far_m=far,
        intrinsics=intrinsics,
        resize_to=resize_to,
    )
