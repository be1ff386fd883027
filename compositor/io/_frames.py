"""The frame-source / frame-sink interface every reader and writer implements.

The pipeline never asks "which format?": :func:`open_source` returns a
:class:`FrameSource` (video through PyAV, image sequence or single still through
OpenImageIO) and :func:`open_sink` a :class:`FrameSink`, both chosen by the path.
Frames cross the interface as (H, W, 3) float32 scene-linear arrays (sinks also take
(H, W, 4) premultiplied RGBA). Both sides stream: one frame is decoded or encoded at a
time, so memory does not grow with the length of the shot.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Sequence
from fractions import Fraction

import numpy as np
import OpenImageIO as oiio

from ..errors import SettingsError

#: Frame rate assumed for image sequences whose files carry none [frames/s]
#: (24 fps is the film and VFX default; EXR "FramesPerSecond" wins when present).
DEFAULT_SEQUENCE_FPS: Fraction = Fraction(24)

#: NTSC-family rates written as decimals (23.976, 29.97, 59.94...) are n * 1000/1001.
_NTSC_BASES = (24, 30, 48, 60, 120)


def fps_fraction(fps: float | Fraction | int | str) -> Fraction:
    """Exact frame rate from a number a user or a file gives.

    ``23.976``/``23.98`` -> 24000/1001, ``29.97`` -> 30000/1001 (and 47.952, 59.94,
    119.88); other floats are rounded to a fraction with denominator <= 1001.

    Raises
    ------
    SettingsError
        Not a finite positive number.
    """
    bad = SettingsError(f"frame rate must be a positive number, got {fps!r}")
    try:
        if isinstance(fps, Fraction):
            value = fps
        elif isinstance(fps, str) and "/" in fps:
            value = Fraction(fps.strip())
        else:
            f = float(fps)
            if not math.isfinite(f):
                raise bad
            value = Fraction(f).limit_denominator(1001)
            for base in _NTSC_BASES:
                ntsc = Fraction(base * 1000, 1001)
                if abs(f - float(ntsc)) < 0.006:
                    value = ntsc
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        raise bad from None
    if not value > 0:
        raise bad
    return value


class FrameSource:
    """Frames of a video, an image sequence or a single still, decoded to scene-linear.

    Attributes
    ----------
    path : str
        The file or pattern opened.
    width, height : int
        Frame size in pixels.
    fps_fraction : fractions.Fraction
        Exact frame rate (``fps`` is the same as a float).
    n_frames : int
        Number of frames (>= 1).
    frame_numbers : list of int or None
        For sequences, the numbers in the file names, in order (``frame_numbers[i]`` is
        the number of index ``i``); None for videos and single stills.
    transfer : {"srgb", "rec709", "linear"}
        How code values were decoded to linear.
    has_audio : bool
        Whether there is an audio stream to carry over.

    Notes
    -----
    Frames are addressed by *index* ``0 .. n_frames-1`` in every source.
    """

    path: str
    width: int
    height: int
    fps_fraction: Fraction
    n_frames: int
    frame_numbers: list[int] | None
    transfer: str
    has_audio: bool

    @property
    def fps(self) -> float:
        """Frame rate [frames/s] as a float."""
        return float(self.fps_fraction)

    @property
    def start_s(self) -> float:
        """Time of frame index 0 on the file's own clock [s] (a video's first timestamp; 0
        for sequences), where an audio span of the same file starts counting."""
        return float(getattr(self, "_start_s", 0.0))

    @property
    def duration_s(self) -> float:
        """Length [s] (n_frames / fps)."""
        return float(self.n_frames / self.fps_fraction)

    def _check_index(self, index: int) -> int:
        i = int(index)
        if not 0 <= i < self.n_frames:
            raise SettingsError(
                f"{self.path}: frame index {index} is outside its {self.n_frames} frames "
                f"(0..{self.n_frames - 1})"
            )
        return i

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as a (H, W, 3) float32 scene-linear array."""
        raise NotImplementedError

    #: Whether :meth:`read_codes` gives the frames' integer code values (videos).
    has_codes: bool = False

    def read_codes(self, index: int) -> np.ndarray:
        """Frame ``index`` as its (H, W, 3) uint8 or uint16 code values (``transfer``-encoded);
        only where :attr:`has_codes`. :meth:`read` is ``decode_integers`` of these."""
        raise NotImplementedError(f"{type(self).__name__} has no integer code values")

    def iter_codes(
        self, indices: Sequence[int] | Iterable[int] | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Like :meth:`iter_frames`, yielding :meth:`read_codes`."""
        for i in range(self.n_frames) if indices is None else indices:
            yield int(i), self.read_codes(i)

    def iter_frames(
        self, indices: Sequence[int] | Iterable[int] | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, frame)`` one at a time (streaming).

        Parameters
        ----------
        indices : iterable of int, optional
            Indices to yield, in this order (default: all). Ascending indices decode
            sequentially without seeking back.
        """
        for i in range(self.n_frames) if indices is None else indices:
            yield int(i), self.read(i)

    def close(self) -> None:
        """Release the file handles; idempotent."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.path!r}, {self.width}x{self.height}, "
            f"{self.n_frames} frames at {self.fps_fraction} fps, transfer={self.transfer!r})"
        )


class FrameSink:
    """Where rendered frames go: a video file or an image sequence.

    Use as a context manager: an exception inside the ``with`` block calls
    :meth:`abort` (no half-written video remains), a clean exit calls :meth:`close`.

    Attributes
    ----------
    path : str
        The output file or pattern.
    width, height : int
        Frame size in pixels.
    fps_fraction : fractions.Fraction
    written : list of str
        Files finished so far (the final video after close; each frame of a sequence).
    """

    path: str
    width: int
    height: int
    fps_fraction: Fraction
    written: list[str]

    def write(self, frame_linear: np.ndarray, frame_number: int) -> None:
        """Encode one (H, W, 3) or (H, W, 4) float32 scene-linear frame."""
        raise NotImplementedError

    def close(self) -> None:
        """Finish: a video's temporary file is moved into place; idempotent."""
        raise NotImplementedError

    def abort(self) -> None:
        """Give up: remove half-written files (finished sequence frames are kept)."""
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def _check_frame(self, frame: np.ndarray) -> np.ndarray:
        a = np.asarray(frame)
        if a.ndim != 3 or a.shape[2] not in (3, 4) or a.shape[:2] != (self.height, self.width):
            raise ValueError(
                f"{self.path}: expected a ({self.height}, {self.width}, 3|4) frame, got shape {a.shape}"
            )
        return a.astype(np.float32, copy=False)


def _image_extensions() -> frozenset[str]:
    exts = set()
    for entry in oiio.get_string_attribute("extension_list").split(";"):
        _, _, listed = entry.partition(":")
        exts.update(e.lower() for e in listed.split(",") if e)
    # FFmpeg handles these better as moving images
    return frozenset(exts - {"gif", "null", "nul"})


IMAGE_EXTENSIONS: frozenset[str] = _image_extensions()


def is_image_path(path: str | os.PathLike) -> bool:
    """Whether the extension is a still-image format OpenImageIO reads or writes."""
    return os.path.splitext(os.fspath(path))[1].lower().lstrip(".") in IMAGE_EXTENSIONS


def open_source(
    path_or_pattern: str | os.PathLike,
    *,
    transfer: str | None = None,
    fps: float | Fraction | None = None,
    colorspace: str | None = None,
) -> FrameSource:
    """Open a video, an image sequence or a single image as a :class:`FrameSource`.

    Parameters
    ----------
    path_or_pattern : str or PathLike
        A video file (``.mp4``, ``.mov``, ``.mkv``... anything FFmpeg reads), a sequence
        pattern (``shot.####.exr``, ``shot.%04d.png``, ``shot.@.jpg``), or one image.
    transfer : {"srgb", "rec709", "linear"}, optional
        How to decode 8/16-bit code values to linear. Default: ``"srgb"`` for integer
        formats (video included), ``"linear"`` for float formats (EXR, .hdr).
    fps : float or Fraction, optional
        Frame rate of an image sequence (default: EXR ``FramesPerSecond`` or 24).
        Ignored for videos, which carry their own.
    colorspace : str, optional
        The plate's colour space in the active OpenColorIO config (``--colorspace``,
        :mod:`compositor.io._colour`); frames are converted to the working space. Instead of
        ``transfer``; srgb / rec709 / linear and the config's same spaces use ``transfer``.

    Returns
    -------
    FrameSource

    Raises
    ------
    InputError
        Missing, unreadable, empty, corrupt, zero frames, a pattern that matches nothing,
        gaps in a sequence — with one line naming the file.
    """
    from ._sequence import ImageSequenceSource
    from ._transfer import check_transfer
    from ._video import VideoSource

    if transfer is not None:
        check_transfer(transfer)
    if colorspace is not None:
        from ._colour import ColourManagedSource, fast_transfer

        if transfer is not None:
            raise SettingsError("give either --transfer or --colorspace, not both")
        transfer = fast_transfer(colorspace, "--colorspace")
        if transfer is None:  # an OCIO processor decodes the plate
            source = open_source(path_or_pattern, transfer="linear", fps=fps)
            return ColourManagedSource(source, colorspace)
    fps_exact = fps_fraction(fps) if fps is not None else None
    path = os.fspath(path_or_pattern)
    from ._patterns import is_pattern

    if is_pattern(path) and not os.path.isfile(path):
        return ImageSequenceSource.from_pattern(path, transfer=transfer, fps=fps_exact)
    if is_image_path(path):
        return ImageSequenceSource.from_still(path, transfer=transfer, fps=fps_exact)
    return VideoSource(path, transfer=transfer)


def open_sink(
    path_or_pattern: str | os.PathLike,
    *,
    width: int,
    height: int,
    fps: float | Fraction,
    codec: str = "libx264",
    crf: int | None = 18,
    pix_fmt: str | None = None,
    audio_from: str | os.PathLike | None = None,
    audio_span_s: tuple[float, float] | None = None,
    transfer: str = "srgb",
    protect: Iterable[str | os.PathLike | None] | None = None,
    image_dtype: str | None = None,
    colour_tags: tuple[int, int] | None = None,
) -> FrameSink:
    """Open a video file or an image sequence for writing; the kind comes from the path.

    Parameters
    ----------
    path_or_pattern : str or PathLike
        ``out.mp4`` / ``.mov`` / ``.mkv``... (video), ``out.####.exr`` / ``out.%04d.png``
        / ``out.@.jpg`` (sequence), or one image path (a single frame, e.g. a preview).
    width, height : int
        Frame size in pixels (odd sizes work; see :class:`~compositor.io.VideoSink`).
    fps : float or Fraction
        Frame rate; pass the source's ``fps_fraction`` to keep it exactly.
    codec : str
        Video encoder (FFmpeg name), H.264 by default.
    crf : int, optional
        Constant rate factor for encoders that have one (x264/x265: 0 = lossless).
    pix_fmt : str, optional
        Video pixel format (default: yuv420p for even sizes, yuv444p for odd sizes).
    audio_from : str or PathLike, optional
        A video whose audio streams are copied (remuxed without re-encoding when the
        output container accepts the codec, else re-encoded).
    audio_span_s : (float, float), optional
        Copy only the audio starting in ``[start, end)`` seconds of ``audio_from``,
        moved to 0 (for a render of part of a clip). Default: all of it.
    transfer : {"srgb", "rec709", "linear"}
        Encoding of integer outputs (video, PNG, JPEG, TIFF); float outputs (EXR, .hdr)
        are always linear.
    protect : iterable of paths or patterns, optional
        Inputs: an output equal to one of them is refused.
    image_dtype : {"half", "float", "uint8", "uint16"}, optional
        Pixel type of image outputs (default: half for EXR, uint8 for PNG/JPEG,
        uint16 for TIFF, float for .hdr).
    colour_tags : (int, int), optional
        A video's FFmpeg (color_trc, color_primaries) tags instead of those of ``transfer``
        (``io._colour.video_colour_tags`` of an OCIO output colour space).

    Returns
    -------
    FrameSink

    Raises
    ------
    SettingsError
        The output is an input, or a setting is invalid.
    InputError
        The output folder cannot be created or written to.
    """
    from ._paths import check_not_protected, prepare_output_folder
    from ._patterns import is_pattern
    from ._sequence import ImageSequenceSink
    from ._transfer import check_transfer
    from ._video import VideoSink

    path = os.fspath(path_or_pattern)
    width, height = _check_size(width, height)
    fps_exact = fps_fraction(fps)
    check_transfer(transfer)
    # the audio source is an input too, whether or not the caller listed it
    check_not_protected(path, [*(protect or ()), audio_from])
    if is_pattern(path) or is_image_path(path):
        created = prepare_output_folder(path)
        return ImageSequenceSink(
            path,
            width=width,
            height=height,
            fps=fps_exact,
            transfer=transfer,
            image_dtype=image_dtype,
            created_folders=created,
            single=not is_pattern(path),
        )
    return VideoSink(
        path,
        width=width,
        height=height,
        fps=fps_exact,
        codec=codec,
        crf=crf,
        pix_fmt=pix_fmt,
        audio_from=audio_from,
        audio_span_s=audio_span_s,
        colour_tags=colour_tags,
        transfer=transfer,
    )


def _check_size(width, height) -> tuple[int, int]:
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError):
        raise SettingsError(f"frame size must be integers, got {width!r} x {height!r}") from None
    if w <= 0 or h <= 0 or w != width or h != height:
        raise SettingsError(f"frame size must be positive integers, got {width!r} x {height!r}")
    return w, h
