"""Depth maps: planar z in metres from EXR channels, 16-bit PNG or .npy (docs/design.md §3, issue 16).

What a file holds (``kind``):

* ``planar`` - z in metres (``scale`` metres per stored unit for integer data);
* ``radial`` - distance along each pixel's ray in metres, converted to z;
* ``inverse`` - relative inverse depth, as monocular estimators (MiDaS, Depth Anything)
  write it: known only up to a scale and shift in inverse depth, so either
  ``depth_range=(near, far)`` says which metres the map's largest and smallest values
  stand for, or ``1/z = scale * value + shift`` (``scale`` in 1/m per unit, ``shift``
  in 1/m, e.g. from a fit to a few measured points);
* ``disparity`` - stereo disparity in pixels of the map (``scale`` pixels per stored
  unit: 1/256 for KITTI's PNGs, 1/16 for OpenCV's fixed point), z = f B / d with the
  baseline B and the focal length f in pixels of the map.

Holes - NaN, ±inf, depth <= 0 (disparity <= 0, inverse depth <= 0) and depth >= the far
limit - are *unknown depth*. By default (``holes="fill"``) they are filled from the
surrounding surface, occlusion-aware (:mod:`compositor.io._holes`); only the sky has no
surface (NaN: no splashes, no occlusion, full rain fog), and the sky is where the
material map says so (a label whose material is ``"sky"``, given with
:meth:`DepthSource.set_sky`). ``holes="sky"`` keeps every hole as no surface (the sky
of a CG render written as +inf); ``holes="error"`` refuses a depth with holes outside
the sky. A depth with *no* valid pixel is an error in every mode, because then the
kind, scale or channel is almost certainly wrong.

Beware renderers that write inverse depth (Nuke's ScanlineRender writes 1/z in
``depth.Z`` by default): pass ``--depth-kind inverse --depth-scale 1``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, SettingsError
from ._holes import fill_depth_holes
from ._images import image_info, read_image_raw
from ._paths import check_input_file, one_line
from ._patterns import is_pattern
from ._sequence import find_sequence

#: Channel names tried, in order, when the caller names none (EXR and other float files).
DEPTH_CHANNELS: tuple[str, ...] = ("Z", "depth.Z", "R", "Y")

#: Default far limit [m]: depths at or beyond it are holes (e.g. OpenCV's
#: reprojectImageTo3D writes 10000 for a missing disparity).
DEFAULT_FAR_M: float = 1.0e4

DEPTH_KINDS: tuple[str, ...] = ("planar", "radial", "inverse", "disparity")

#: What becomes of the holes: filled from the surface around them, no surface, or an error.
HOLE_MODES: tuple[str, ...] = ("fill", "sky", "error")

#: What ``--depth-scale`` means for each kind (for the messages).
_SCALE_UNITS = {
    "planar": "metres per unit, e.g. 0.001 for millimetres",
    "radial": "metres per unit, e.g. 0.001 for millimetres",
    "inverse": "1/m per unit, with --depth-shift; or give --depth-range NEAR,FAR",
    "disparity": "pixels per unit, e.g. 0.00390625 = 1/256 for KITTI, 0.0625 = 1/16 for OpenCV",
}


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
    path: str | os.PathLike,
    *,
    channel: str | None = None,
    scale: float | None = None,
    kind: str = "planar",
) -> np.ndarray:
    """The stored values of one depth file times ``scale``, before conversion and holes.

    Parameters
    ----------
    path : str or PathLike
        ``.exr`` (or another float image), 8/16-bit PNG/TIFF, or ``.npy``.
    channel : str, optional
        Channel to read; default the first of Z, depth.Z, R, Y (float images) or the
        grey plane (integer images).
    scale : float, optional
        Units per stored unit (metres for planar/radial, pixels for disparity, 1/m for
        inverse). Required for integer images and integer .npy arrays, except for
        ``kind="inverse"`` (a ``--depth-range`` normalises the stored codes); default 1
        for float data.
    kind : {"planar", "radial", "inverse", "disparity"}
        What the values are (only for the messages and the integer-scale rule).

    Returns
    -------
    (H, W) float32
        Values in the kind's unit; may contain NaN/inf/negative values.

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
        if np.issubdtype(values.dtype, np.integer) and scale is None and kind != "inverse":
            raise InputError(path, f"integer depth needs --depth-scale ({_SCALE_UNITS[kind]})")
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
    if scale is None and kind != "inverse":
        what = "disparity" if kind == "disparity" else "depth"
        raise InputError(path, f"a {bits}-bit {what} image needs --depth-scale ({_SCALE_UNITS[kind]})")
    if channel is not None:
        raw = read_image_raw(path, channels=[channel], what="depth")
        plane = raw[:, :, 0]
    else:
        raw = read_image_raw(path, what="depth")
        plane = _grey_plane(path, raw, info.channels)
    # integer codes are the stored units (not normalised to [0, 1])
    return (plane.astype(np.float64) * (1.0 if scale is None else scale)).astype(np.float32)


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


def inverse_range_to_planar(values: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """Relative inverse depth to planar z, given the metres its extremes stand for.

    Monocular estimators give inverse depth up to an affine map (Ranftl et al., "Towards
    Robust Monocular Depth Estimation", TPAMI 2022: scale and shift in disparity space).
    The map's largest value is taken to be ``near_m`` and its smallest ``far_m``, linearly
    in between in 1/z: 1/z = 1/far + t (1/near - 1/far), t = (v - v_min) / (v_max - v_min).

    Parameters
    ----------
    values : (H, W) float
        Inverse depth in any unit; non-finite values are holes (stay NaN).
    near_m, far_m : float
        0 < near_m < far_m, finite.

    Returns
    -------
    (H, W) float32
        Planar z [m] in [near_m, far_m]; NaN at holes.

    Raises
    ------
    ValueError
        Fewer than two distinct finite values (no range to map).
    """
    v = np.asarray(values, np.float64)
    finite = np.isfinite(v)
    if not finite.any():
        return np.full(v.shape, np.nan, np.float32)
    lo, hi = float(v[finite].min()), float(v[finite].max())
    if not hi > lo:
        raise ValueError(f"has a single value ({lo:g}) where it has any")
    t = (v - lo) / (hi - lo)
    inverse = 1.0 / far_m + t * (1.0 / near_m - 1.0 / far_m)
    return np.where(finite, 1.0 / inverse, np.nan).astype(np.float32)


def inverse_to_planar(inverse: np.ndarray, shift_per_m: float = 0.0) -> np.ndarray:
    """Planar z = 1 / (inverse + shift) [m]; NaN where that inverse depth is not > 0.

    Parameters
    ----------
    inverse : (H, W) float
        Inverse depth [1/m] (the stored values times ``--depth-scale``).
    shift_per_m : float
        ``--depth-shift`` [1/m].

    Returns
    -------
    (H, W) float32
    """
    inv = np.asarray(inverse, np.float64) + float(shift_per_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(inv) & (inv > 0), 1.0 / inv, np.nan).astype(np.float32)


def disparity_to_planar(disparity_px: np.ndarray, baseline_m: float, focal_px: float) -> np.ndarray:
    """Planar z = f B / d of a rectified stereo pair [m]; NaN where d is not > 0.

    Parameters
    ----------
    disparity_px : (H, W) float
        Disparity in pixels of this map.
    baseline_m : float
        Distance between the two cameras' centres [m].
    focal_px : float
        Focal length in pixels of this map (scaled with its resolution).

    Returns
    -------
    (H, W) float32
    """
    d = np.asarray(disparity_px, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = float(focal_px) * float(baseline_m) / d
    return np.where(np.isfinite(d) & (d > 0), z, np.nan).astype(np.float32)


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


@dataclass(frozen=True)
class HoleCounts:
    """What the hole handling did to one depth frame, in pixels.

    Attributes
    ----------
    filled : int
        Holes filled from the surrounding surface (``holes="fill"``).
    sky : int
        Sky pixels (no surface), from :meth:`DepthSource.set_sky`.
    unfilled : int
        Holes outside the sky left as no surface (``holes="sky"``).
    total : int
    """

    filled: int
    sky: int
    unfilled: int
    total: int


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
    kind : {"planar", "radial", "inverse", "disparity"}
    far_m : float
    holes : {"fill", "sky", "error"}
    sky : (H, W) bool ndarray or None
        Pixels with no surface whatever the depth says (:meth:`set_sky`); None also where
        the sky is per frame (a mask sequence): :meth:`sky_for` gives each frame's.

    Notes
    -----
    Frame index ``i`` of the video uses the ``i``-th file of a depth sequence (so the
    numbering of the two sequences may differ). Arrays are returned read-only; the
    static depth is cached, a sequence keeps only its last two frames.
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
        holes="fill",
        depth_range=None,
        shift_per_m=None,
        baseline_m=None,
    ):
        self.path = path
        self._resize_to = resize_to
        self._files = files
        self.frame_numbers = frame_numbers
        self.n_frames = len(files)
        self.is_static = frame_numbers is None
        self.kind = kind
        self.far_m = far_m
        self.holes = holes
        self.sky: np.ndarray | None = None
        self._sky_for = None
        self._sky_source = ""
        self._channel = channel
        self._scale = scale
        self._depth_range = depth_range
        self._shift_per_m = shift_per_m
        self._baseline_m = baseline_m
        self._intrinsics = intrinsics
        # the last two frames: the renderer's thread and the one preparing the next frame ask
        # for neighbouring frames (compositor.pipeline.render)
        self._raw_cache: dict[int, np.ndarray] = {}
        # (file index, id of its sky) -> (sky, z, counts); the sky is kept so that its id stays its own
        self._cache: dict[tuple[int, int], tuple[np.ndarray | None, np.ndarray, HoleCounts]] = {}
        self._native_size: tuple[int, int] | None = None
        first = self._raw(0)
        self.height, self.width = first.shape

    def set_sky(self, sky, source: str = "the material map") -> None:
        """Mark the pixels that are sky (no surface), e.g. the labels of material ``"sky"``.

        Parameters
        ----------
        sky : (height, width) bool ndarray, callable or None
            The sky of every frame; or ``sky(index)`` -> (height, width) bool ndarray or
            None, the sky of video frame index ``index`` (a per-frame mask sequence, whose
            sky moves with the camera). A callable should return the same array object for
            the same sky: the filled depth is cached by (depth file, sky object).
        source : str
            Where the sky comes from, for the messages.
        """
        if callable(sky):
            self.sky = None
            self._sky_for = sky
        else:
            self.sky = self._checked_sky(sky)
            self._sky_for = None
        self._sky_source = source
        self._cache = {}

    def _checked_sky(self, sky) -> np.ndarray | None:
        if sky is None:
            return None
        sky = np.asarray(sky, bool)
        if sky.shape != (self.height, self.width):
            raise SettingsError(
                f"the sky mask is {sky.shape[1]}x{sky.shape[0]}, the depth {self.width}x{self.height}"
            )
        if sky.flags.writeable:
            sky = sky.copy()
            sky.setflags(write=False)
        return sky

    def sky_for(self, index: int) -> np.ndarray | None:
        """(height, width) bool sky of video frame index ``index`` (None: no pixel is sky)."""
        if self._sky_for is None:
            return self.sky
        return self._checked_sky(self._sky_for(int(index)))

    def _values_to_z(self, path: str, values: np.ndarray) -> np.ndarray:
        """The file's values as planar z [m] (holes NaN), at the file's resolution."""
        if self.kind == "inverse":
            if self._depth_range is not None:
                try:
                    return inverse_range_to_planar(values, *self._depth_range)
                except ValueError as exc:
                    raise InputError(
                        path, f"{exc}: --depth-range needs an inverse-depth map with a range of values"
                    ) from None
            return inverse_to_planar(values, self._shift_per_m or 0.0)
        if self.kind == "disparity":
            h, w = values.shape
            k = self._intrinsics
            focal = k.fx * w / k.width  # the focal length in pixels of the disparity map
            return disparity_to_planar(values, self._baseline_m, focal)
        return values

    def _raw(self, file_index: int) -> np.ndarray:
        """Planar z of a file at the output size, holes NaN, before sky and filling."""
        cached = self._raw_cache.get(file_index)
        if cached is not None:
            return cached
        path = self._files[file_index]
        values = load_depth_values(path, channel=self._channel, scale=self._scale, kind=self.kind)
        if self._native_size is None:
            self._native_size = values.shape
        elif values.shape != self._native_size:
            raise InputError(
                path,
                f"depth is {values.shape[1]}x{values.shape[0]} but the first depth frame is "
                f"{self._native_size[1]}x{self._native_size[0]}",
            )
        z = mark_holes(self._values_to_z(path, values), self.far_m)
        if self.kind == "radial":
            z = mark_holes(radial_to_planar(z, self._intrinsics), self.far_m)
        if self._resize_to is not None and (z.shape[1], z.shape[0]) != self._resize_to:
            z = resize_depth_nearest(z, *self._resize_to)
        if np.isnan(z).all():
            hint = {
                "inverse": "--depth-range / --depth-scale / --depth-shift",
                "disparity": "--depth-scale / --baseline-m",
            }.get(self.kind, "--depth-scale / --depth-channel / --depth-kind")
            raise InputError(
                path,
                "has no valid depth: every pixel is NaN, inf, <= 0 or >= the far limit "
                f"({self.far_m:g} m) read as {self.kind} depth; check {hint}",
            )
        z.setflags(write=False)
        self._raw_cache = {i: v for i, v in self._raw_cache.items() if i == file_index - 1} | {file_index: z}
        return z

    def _load(self, index: int) -> tuple[np.ndarray, HoleCounts]:
        file_index = self._file_index(index)
        sky_given = self.sky_for(index)
        key = (file_index, id(sky_given))
        cached = self._cache.get(key)
        if cached is not None:
            return cached[1], cached[2]
        path = self._files[file_index]
        raw = self._raw(file_index)
        holes = np.isnan(raw)
        sky = np.zeros(raw.shape, bool) if sky_given is None else sky_given
        holes &= ~sky
        n_holes = int(holes.sum())
        if self.holes == "sky" or n_holes == 0:
            z = raw.copy()
            z[sky] = np.nan
            counts = HoleCounts(0, int(sky.sum()), n_holes, raw.size)
        elif self.holes == "error":
            raise InputError(
                path,
                f"{n_holes} pixels ({100 * n_holes / raw.size:.1f} %) have no depth (NaN, inf, <= 0 or "
                f">= {self.far_m:g} m) outside the sky; let rainify fill them (--holes fill) or treat them "
                "as sky (--holes sky, or a material named 'sky' in the material map)",
            )
        else:
            if (holes | sky).all():
                raise InputError(path, f"has no valid depth outside the sky ({self._sky_source})")
            try:
                z = fill_depth_holes(raw, holes, sky=sky)
            except ValueError as exc:  # holes walled in by sky on every side
                raise InputError(path, f"cannot fill its holes: {exc} ({self._sky_source})") from None
            z[sky] = np.nan
            counts = HoleCounts(n_holes, int(sky.sum()), 0, raw.size)
        z.setflags(write=False)
        # the last two (file, sky) pairs: neighbouring frames, as the raw cache
        self._cache = dict(list(self._cache.items())[-1:]) | {key: (sky_given, z, counts)}
        if self.is_static and self._sky_for is None:
            # one depth and one sky: the filled depth is all a render asks for from now on, so
            # the raw map is not kept beside it (8 MB at 1080p, issue 17's peak memory); a new
            # sky (set_sky) reads the file again
            self._raw_cache = {}
        return z, counts

    def _file_index(self, index: int) -> int:
        if self.is_static:
            return 0
        i = int(index)
        if not 0 <= i < self.n_frames:
            raise InputError(
                self.path,
                f"the depth sequence has {self.n_frames} frames; frame index {index} is needed",
            )
        return i

    def for_index(self, index: int) -> np.ndarray:
        """Planar depth z [m] for video frame index ``index``: (H, W) float32, holes filled
        (``holes="fill"``), NaN = no surface (sky)."""
        return self._load(index)[0]

    def hole_counts(self, index: int) -> HoleCounts:
        """How many pixels of frame ``index`` were filled, are sky, or stay holes."""
        return self._load(index)[1]

    def hole_fraction(self, index: int) -> float:
        """Fraction of pixels without depth (NaN: sky and unfilled holes) in frame ``index``, in [0, 1)."""
        return float(np.isnan(self.for_index(index)).mean())

    def notice(self, index: int = 0) -> str | None:
        """One line on what the hole handling did to frame ``index`` (None when nothing)."""
        c = self.hole_counts(index)
        where = "" if self.is_static else " (first depth frame)" if index == 0 else f" (depth frame {index})"
        if self.holes == "sky":
            if c.unfilled + c.sky:
                return (
                    f"{self.path}{where}: {100 * (c.unfilled + c.sky) / c.total:.1f} % of the pixels have no "
                    "surface (NaN, inf or <= 0, or sky; --holes sky): no splashes and no occlusion there"
                )
            return None
        if not (c.sky or c.filled):
            return None
        filled = (
            f"{c.filled} pixels ({100 * c.filled / c.total:.1f} %) without depth were filled from "
            "the surrounding surface"
        )
        if not c.sky:
            return (
                f"{self.path}{where}: {filled}; no pixel is sky "
                "(name the sky's label 'sky' in the material map, or pass --holes sky)"
            )
        return (
            f"{self.path}{where}: {100 * c.sky / c.total:.1f} % of the pixels have no surface ({c.sky} "
            f"pixels of sky, {self._sky_source}: no splashes, no occlusion, the full rain fog); {filled}"
        )

    def __repr__(self) -> str:
        what = "static" if self.is_static else f"{self.n_frames} frames"
        return (
            f"DepthSource({self.path!r}, {self.width}x{self.height}, {what}, {self.kind}, holes={self.holes})"
        )


def _check_pair(value, flag: str) -> tuple[float, float]:
    try:
        near, far = (float(v) for v in value)
    except (TypeError, ValueError):
        raise SettingsError(f"{flag} must be two numbers NEAR,FAR in metres, got {value!r}") from None
    if not (math.isfinite(near) and math.isfinite(far) and 0.0 < near < far):
        raise SettingsError(f"{flag} must be 0 < NEAR < FAR, finite, in metres, got {near:g},{far:g}")
    return near, far


def read_depth(
    path_or_pattern: str | os.PathLike,
    *,
    channel: str | None = None,
    scale: float | None = None,
    kind: str = "planar",
    far_m: float = DEFAULT_FAR_M,
    intrinsics=None,
    resize_to: tuple[int, int] | None = None,
    holes: str = "fill",
    depth_range: tuple[float, float] | None = None,
    shift_per_m: float | None = None,
    baseline_m: float | None = None,
) -> DepthSource:
    """Open a depth map (one file: static camera) or a depth sequence (a pattern).

    Parameters
    ----------
    path_or_pattern : str or PathLike
        ``depth.exr``, ``depth.####.exr``, ``depth.png`` (8/16-bit), ``depth.npy``...
    channel : str, optional
        Channel name (default: the first of Z, depth.Z, R, Y).
    scale : float, optional
        Units per stored unit (see the module notes); required for integer PNG/TIFF and
        integer .npy, except inverse depth with ``depth_range``.
    kind : {"planar", "radial", "inverse", "disparity"}
        What the file holds (module notes).
    far_m : float
        Depths at or beyond this [m] are holes.
    intrinsics : compositor.scene.camera.Intrinsics, optional
        Needed for ``kind="radial"`` and ``"disparity"`` (its focal length).
    resize_to : (int, int), optional
        ``(width, height)`` to resample every depth frame to, by nearest pixel centre
        (for ``--resize-depth``; the kind's conversion happens before, at the file's size).
    holes : {"fill", "sky", "error"}
        What becomes of the holes outside the sky (module notes).
    depth_range : (float, float), optional
        ``(near, far)`` [m] of an inverse map's largest and smallest values.
    shift_per_m : float, optional
        Inverse depth added after ``scale`` [1/m] (inverse maps, with ``scale``).
    baseline_m : float, optional
        Stereo baseline [m] (disparity maps).

    Returns
    -------
    DepthSource

    Raises
    ------
    InputError
        Unreadable file, no depth channel, missing scale, a sequence that matches
        nothing or has gaps, or no valid pixel at all.
    SettingsError
        Bad ``kind``, ``holes``, ``scale``, ``far_m`` or range, a missing value the kind
        needs, or a value the kind does not use.
    """
    if kind not in DEPTH_KINDS:
        raise SettingsError(f"--depth-kind must be one of {', '.join(DEPTH_KINDS)}, got {kind!r}")
    if holes not in HOLE_MODES:
        raise SettingsError(f"--holes must be one of {', '.join(HOLE_MODES)}, got {holes!r}")
    if kind in ("radial", "disparity") and intrinsics is None:
        raise SettingsError(f"--depth-kind {kind} needs the camera intrinsics (--fov or --focal-px)")
    check_depth_kind_settings(kind, scale, depth_range, shift_per_m, baseline_m)
    if depth_range is not None:
        depth_range = _check_pair(depth_range, "--depth-range")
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
        holes=holes,
        depth_range=depth_range,
        shift_per_m=shift_per_m,
        baseline_m=baseline_m,
    )


def check_depth_kind_settings(
    kind: str,
    scale: float | None,
    depth_range: tuple[float, float] | None,
    shift_per_m: float | None,
    baseline_m: float | None,
    focal_px: float | None = None,
    *,
    need_focal: bool = False,
) -> None:
    """Every value the depth kind needs is given, and none it does not use (SettingsError).

    ``need_focal``: a disparity also needs an explicit focal length (``--focal-px``), as
    the main job checks; :func:`read_depth` takes it from the intrinsics it is given.
    """
    if kind == "inverse":
        if depth_range is None and scale is None:
            raise SettingsError(
                "--depth-kind inverse needs --depth-range NEAR,FAR (the metres its largest and smallest "
                "values stand for) or --depth-scale (1/m per unit, with --depth-shift)"
            )
        if depth_range is not None and (scale is not None or shift_per_m is not None):
            raise SettingsError("give --depth-range or --depth-scale/--depth-shift, not both")
        if shift_per_m is not None and scale is None:
            raise SettingsError("--depth-shift needs --depth-scale (1/z = scale x value + shift)")
    else:
        if depth_range is not None:
            raise SettingsError(f"--depth-range is for --depth-kind inverse, not {kind}")
        if shift_per_m is not None:
            raise SettingsError(f"--depth-shift is for --depth-kind inverse, not {kind}")
    if kind == "disparity":
        if baseline_m is None:
            raise SettingsError("--depth-kind disparity needs --baseline-m (the stereo baseline in metres)")
        if need_focal and focal_px is None:
            raise SettingsError(
                "--depth-kind disparity needs --focal-px (the rectified camera's focal length in pixels)"
            )
    elif baseline_m is not None:
        raise SettingsError(f"--baseline-m is for --depth-kind disparity, not {kind}")
    if baseline_m is not None and not (
        isinstance(baseline_m, int | float) and math.isfinite(baseline_m) and baseline_m > 0
    ):
        raise SettingsError(f"--baseline-m must be a positive number of metres, got {baseline_m!r}")
    if shift_per_m is not None and not (isinstance(shift_per_m, int | float) and math.isfinite(shift_per_m)):
        raise SettingsError(f"--depth-shift must be a finite number (1/m), got {shift_per_m!r}")
