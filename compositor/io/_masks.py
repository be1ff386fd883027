"""Material masks: integer label images and colour-palette images.

Values are read exactly as stored (OpenImageIO would otherwise premultiply by an alpha
channel, corrupting labels). JPEG masks are refused: their compression invents labels
and colours along every edge.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ._images import image_info, read_image_raw

_LOSSY = ("jpeg", "jpeg2000", "webp", "heif")


def _check_lossless(info, what: str) -> None:
    if info.format_name in _LOSSY:
        raise InputError(
            info.path,
            f"{what} is a lossy {info.format_name.upper()} (compression changes values at "
            "edges); save it as PNG",
        )


def read_mask_labels(path: str | os.PathLike) -> np.ndarray:
    """Read an integer label mask.

    Parameters
    ----------
    path : str or PathLike
        8- or 16-bit single-channel image (PNG; a grey image stored as RGB with
        R = G = B is accepted; an alpha channel is ignored). Float images are accepted
        when every value is an integer.

    Returns
    -------
    (H, W) int32
        Labels.

    Raises
    ------
    InputError
        Unreadable, lossy, colour, or non-integer values.
    """
    path = os.fspath(path)
    info = image_info(path, what="mask")
    _check_lossless(info, "mask")
    raw = read_image_raw(path, what="mask")
    names = list(info.channels)
    colour = [names.index(c) for c in ("R", "G", "B") if c in names]
    if len(colour) == 3:
        r, g, b = (raw[:, :, i] for i in colour)
        if not (np.array_equal(r, g) and np.array_equal(r, b)):
            raise InputError(
                path,
                "mask is a colour image (R, G, B differ); a label mask is a single-channel "
                "8/16-bit PNG — for a colour-palette mask give the colours in [colors] of "
                "the material map",
            )
        plane = r
    else:
        plane = raw[:, :, 0]
    if np.issubdtype(plane.dtype, np.floating):
        finite = np.isfinite(plane)
        if not finite.all() or not np.array_equal(plane, np.round(plane)):
            raise InputError(path, "mask has non-integer values; label masks are 8/16-bit integer PNGs")
    return plane.astype(np.int32)


def read_mask_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read a colour-palette mask.

    Parameters
    ----------
    path : str or PathLike
        8-bit RGB(A) image (PNG, also palette PNGs, which are expanded to RGB). 16-bit
        images are reduced to 8 bits by rounding v / 257 (exact for images saved from
        8-bit colours). A grey image gives R = G = B.

    Returns
    -------
    (H, W, 3) uint8

    Raises
    ------
    InputError
        Unreadable, lossy, or float pixels.
    """
    path = os.fspath(path)
    info = image_info(path, what="mask")
    _check_lossless(info, "mask")
    raw = read_image_raw(path, what="mask")
    if raw.dtype not in (np.uint8, np.uint16):
        raise InputError(path, f"colour masks are 8-bit images, this one is {info.pixel_type}")
    names = list(info.channels)
    if all(c in names for c in ("R", "G", "B")):
        rgb = raw[:, :, [names.index("R"), names.index("G"), names.index("B")]]
    elif raw.shape[2] >= 3:
        rgb = raw[:, :, :3]
    else:
        rgb = np.repeat(raw[:, :, :1], 3, axis=2)
    if rgb.dtype == np.uint16:
        rgb = np.round(rgb.astype(np.float64) / 257.0)
    return np.ascontiguousarray(rgb, dtype=np.uint8)


class MaskSource:
    """Per-frame material labels: one mask image, or one per frame (a sequence); use :func:`open_mask`.

    Attributes
    ----------
    path : str
        The file or the pattern, as given.
    width, height : int
        Size of the first mask frame.
    n_frames : int
        1 for one image, else the length of the sequence.
    frame_numbers : list of int or None
        Numbers of a sequence's files; None for one image.
    is_static : bool
        One mask for every frame.

    Notes
    -----
    Frame index ``i`` of the video uses the ``i``-th file of a mask sequence, as a depth
    sequence does (:class:`compositor.io.DepthSource`), so the numbering of the sequences
    may differ. Labels are returned read-only; a sequence keeps its last two frames, and a
    frame whose labels equal the previous file's returns that file's array (the same
    object), so that the scene geometry built from it is reused, as for a static mask.
    """

    def __init__(self, path: str, files: list[str], frame_numbers: list[int] | None, *, decode, size=None):
        self.path = path
        self._files = files
        self.frame_numbers = frame_numbers
        self.n_frames = len(files)
        self.is_static = frame_numbers is None
        self._decode = decode
        self._size = size
        self._cache: dict[int, np.ndarray] = {}
        self._first_size: tuple[int, int] | None = None
        first = self.for_index(0)
        self.height, self.width = first.shape
        # every frame's size from its header (cheap), so that a wrong one is refused before
        # the first frame renders; the labels themselves are read when their frame is
        for path in files[1:]:
            info = image_info(path, what="mask")
            _check_lossless(info, "mask")
            if (info.width, info.height) != (self.width, self.height):
                what = "the video" if size is not None else "the first mask frame"
                raise InputError(
                    path, f"is {info.width}x{info.height} but {what} is {self.width}x{self.height}"
                )

    def file_of(self, index: int) -> str:
        """The mask file of video frame index ``index``."""
        return self._files[self._file_index(index)]

    def _file_index(self, index: int) -> int:
        if self.is_static:
            return 0
        i = int(index)
        if not 0 <= i < self.n_frames:
            raise InputError(
                self.path, f"the mask sequence has {self.n_frames} frames; frame index {index} is needed"
            )
        return i

    def for_index(self, index: int) -> np.ndarray:
        """Labels of video frame index ``index``: (height, width) int32, read-only.

        Raises
        ------
        InputError
            Naming the frame's file: unreadable, lossy, labels the decoder refuses, or a
            size other than the first frame's (or the ``size`` given to :func:`open_mask`).
        """
        i = self._file_index(index)
        cached = self._cache.get(i)
        if cached is not None:
            return cached
        path = self._files[i]
        labels = np.asarray(self._decode(path), np.int32)
        want = self._size if self._size is not None else self._first_size
        if want is not None and (labels.shape[1], labels.shape[0]) != tuple(want):
            what = "the video" if self._size is not None else "the first mask frame"
            got = f"{labels.shape[1]}x{labels.shape[0]}"
            raise InputError(path, f"is {got} but {what} is {want[0]}x{want[1]}")
        self._first_size = self._first_size or (labels.shape[1], labels.shape[0])
        previous = self._cache.get(i - 1)
        if previous is not None and np.array_equal(previous, labels):
            labels = previous
        else:
            labels.setflags(write=False)
        self._cache = {k: v for k, v in self._cache.items() if k == i - 1} | {i: labels}
        return labels

    def __repr__(self) -> str:
        what = "static" if self.is_static else f"{self.n_frames} frames"
        return f"MaskSource({self.path!r}, {self.width}x{self.height}, {what})"


def open_mask(
    path_or_pattern: str | os.PathLike, *, decode=None, size: tuple[int, int] | None = None
) -> MaskSource:
    """Open a material mask: one image (the same labels for every frame) or a per-frame sequence.

    Parameters
    ----------
    path_or_pattern : str or PathLike
        ``mask.png``, or a pattern ``mask.####.png`` / ``mask.%04d.png`` / ``mask.@.png``
        (:func:`compositor.io._patterns.parse_pattern`; contiguous frames, as every input
        sequence). An existing file whose name looks like a pattern is one image.
    decode : callable, optional
        ``decode(path) -> (H, W) int`` labels of one file, raising InputError naming it
        (e.g. a colour-palette mask through the material map, and its label check);
        default :func:`read_mask_labels`.
    size : (int, int), optional
        ``(width, height)`` every frame must have (the video's).

    Returns
    -------
    MaskSource
        With the first frame read and checked.

    Raises
    ------
    InputError
        A missing file, a sequence that matches nothing or has gaps, or a bad first frame.
    """
    from ._paths import check_input_file
    from ._patterns import is_pattern
    from ._sequence import find_sequence

    path = os.fspath(path_or_pattern)
    if is_pattern(path) and not os.path.isfile(path):
        frames, files = find_sequence(path, what="mask")
    else:
        check_input_file(path, "mask")
        frames, files = None, [path]
    return MaskSource(path, files, frames, decode=decode or read_mask_labels, size=size)
