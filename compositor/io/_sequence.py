"""Image sequences (and single stills) in and out, through OpenImageIO."""

from __future__ import annotations

import os
import re
from fractions import Fraction

import numpy as np

from ..errors import InputError, SettingsError
from ._frames import DEFAULT_SEQUENCE_FPS, FrameSink, FrameSource, fps_fraction
from ._images import ImageInfo, _format_name, image_info, read_image_with_info, write_image
from ._paths import check_input_file, remove_empty_folders, remove_stale_temps
from ._patterns import frame_set_text, parse_pattern
from ._transfer import check_transfer, decode, decode_integers, encode_integers

#: Default stored pixel type of image outputs, by OpenImageIO format name.
DEFAULT_IMAGE_DTYPE: dict[str, str] = {
    "openexr": "half",
    "png": "uint8",
    "jpeg": "uint8",
    "tiff": "uint16",
    "hdr": "float",
}

_FLOAT_TYPES = ("half", "float")

#: Formats without an alpha channel: RGBA frames are stored over black (their
#: premultiplied colour).
_NO_ALPHA = ("jpeg", "hdr")


def rgb_of(pixels: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
    """The colour planes of an image as (H, W, 3), by channel name where possible.

    ``R, G, B`` by name (any order, other channels ignored); otherwise one grey
    channel (``Y``, or the first of Y/A) repeated three times; otherwise the first three.
    """
    names = list(channels)
    if all(c in names for c in ("R", "G", "B")):
        return pixels[:, :, [names.index("R"), names.index("G"), names.index("B")]]
    if pixels.shape[2] < 3 or names[:1] == ["Y"]:
        grey = names.index("Y") if "Y" in names else 0
        return np.repeat(pixels[:, :, grey : grey + 1], 3, axis=2)
    return pixels[:, :, :3]


def find_sequence(pattern_text: str, what: str = "frame") -> tuple[list[int], list[str]]:
    """Frame numbers and files of an input sequence, in order.

    Raises
    ------
    InputError
        A bad pattern, a missing folder, nothing matching (with a hint when files of
        another padding exist), gaps between the first and last frame, or an empty file.
    """
    try:
        pattern = parse_pattern(pattern_text)
    except SettingsError as exc:
        raise InputError(pattern_text, str(exc).split(": ", 1)[-1]) from None
    folder = pattern.folder or "."
    if not os.path.isdir(folder):
        raise InputError(pattern_text, f"the folder {folder} does not exist")
    found = pattern.scan()
    if not found:
        hint = ""
        near = pattern.near_misses()
        if near:
            hint = (
                f" (but {', '.join(near)} exist: the padding differs; #### means 4 digits, @ or %d unpadded)"
            )
        raise InputError(pattern_text, f"no files match this sequence pattern{hint}")
    frames = list(found)
    expected = range(frames[0], frames[-1] + 1)
    if len(frames) != len(expected):
        missing = sorted(set(expected) - set(frames))
        raise InputError(
            pattern_text,
            f"the sequence has gaps: frames {frame_set_text(missing)} are missing "
            f"(found {frame_set_text(frames)})",
        )
    files = list(found.values())
    for f in files:
        if os.path.getsize(f) == 0:
            raise InputError(f, f"{what} file is empty (0 bytes)")
    return frames, files


class ImageSequenceSource(FrameSource):
    """Frames from numbered image files, or from one still image.

    Use :func:`compositor.io.open_source`. Integer formats (PNG, JPEG, 8/16-bit TIFF)
    are decoded from ``transfer`` (default sRGB); float formats (EXR, .hdr) are linear.
    Only the header of the first frame is read on open; each frame file is checked
    when it is read (a frame of another size, or a corrupt one, is an InputError
    naming that file).
    """

    def __init__(
        self,
        path: str,
        files: list[str],
        frame_numbers: list[int] | None,
        *,
        transfer: str | None,
        fps: Fraction | None,
        what: str = "frame",
    ):
        self.path = path
        self._what = what
        self._files = files
        self.frame_numbers = frame_numbers
        self.n_frames = len(files)
        self.has_audio = False
        first: ImageInfo = image_info(files[0], what=what)
        self.width, self.height = first.width, first.height
        self._first = first
        self.transfer = check_transfer(transfer) if transfer else ("linear" if first.is_float else "srgb")
        self.fps_fraction = fps if fps is not None else self._fps_from_header(files[0])

    @staticmethod
    def _fps_from_header(path: str) -> Fraction:
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(path)
        try:
            value = inp.spec().getattribute("FramesPerSecond") if inp is not None else None
        finally:
            if inp is not None:
                inp.close()
        if isinstance(value, tuple | list) and len(value) == 2 and value[1]:
            value = Fraction(int(value[0]), int(value[1]))
        if value:
            try:
                return fps_fraction(value)
            except SettingsError:
                pass
        return DEFAULT_SEQUENCE_FPS

    @classmethod
    def from_pattern(
        cls, pattern_text: str, *, transfer: str | None, fps: Fraction | None
    ) -> ImageSequenceSource:
        """Open every file matching ``pattern_text``; the frames must be contiguous."""
        frames, files = find_sequence(pattern_text)
        return cls(pattern_text, files, frames, transfer=transfer, fps=fps)

    @classmethod
    def from_still(cls, path: str, *, transfer: str | None, fps: Fraction | None) -> ImageSequenceSource:
        """One image as a one-frame source (``frame_numbers`` is None)."""
        check_input_file(path, "image")
        return cls(path, [path], None, transfer=transfer, fps=fps, what="image")

    def frame_path(self, index: int) -> str:
        """The file of frame ``index``."""
        return self._files[self._check_index(index)]

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as (H, W, 3) float32 scene-linear."""
        path = self.frame_path(index)
        info, raw = read_image_with_info(path, what=self._what)
        if (info.width, info.height) != (self.width, self.height):
            raise InputError(
                path,
                f"frame is {info.width}x{info.height} but the sequence is {self.width}x{self.height}",
            )
        rgb = rgb_of(raw, info.channels)
        if rgb.dtype in (np.uint8, np.uint16):
            return np.ascontiguousarray(decode_integers(rgb, self.transfer))
        rgb = np.ascontiguousarray(rgb, dtype=np.float32)
        return rgb if self.transfer == "linear" else decode(rgb, self.transfer)


class ImageSequenceSink(FrameSink):
    """Writes each frame to its own file, atomically (temporary file, then rename).

    EXR/.hdr get linear float (half by default for EXR, with the frame rate in the EXR
    ``FramesPerSecond`` attribute); PNG/JPEG/TIFF get code values encoded with
    ``transfer``. RGBA frames are premultiplied: EXR stores them as they are (what Nuke
    expects); integer PNG/TIFF, whose alpha is straight, get the colour un-premultiplied
    (in linear light, before encoding); JPEG and .hdr have no alpha, so the frame is
    stored composited over black (= its premultiplied colour).
    """

    def __init__(
        self,
        path: str,
        *,
        width: int,
        height: int,
        fps: Fraction,
        transfer: str,
        image_dtype: str | None,
        created_folders: list[str],
        single: bool,
    ):
        self.path = path
        self.width, self.height = width, height
        self.fps_fraction = fps
        self.transfer = transfer
        self._single = single
        self._pattern = None if single else parse_pattern(path)
        self._format = _format_name(self._pattern.format(1) if self._pattern else path)
        self.image_dtype = image_dtype or DEFAULT_IMAGE_DTYPE.get(self._format, "uint8")
        if self._format == "openexr" and self.image_dtype not in _FLOAT_TYPES:
            raise SettingsError(f"{path}: EXR frames are 'half' or 'float', not {image_dtype!r}")
        self._created = created_folders
        if self._pattern is not None:
            p = self._pattern
            ext = os.path.splitext(p.format(1))[1]  # not of the suffix: ".exr" has no ext
            stem_tail = p.suffix[: len(p.suffix) - len(ext)]
            remove_stale_temps(p.format(1), re.escape(p.prefix) + r"-?\d+" + re.escape(stem_tail))
        else:
            remove_stale_temps(path)
        self.written: list[str] = []
        self._closed = False

    def frame_path(self, frame_number: int) -> str:
        """The file frame ``frame_number`` is written to."""
        return self.path if self._pattern is None else self._pattern.format(frame_number)

    def write(self, frame_linear: np.ndarray, frame_number: int) -> None:
        """Write one frame to its file (atomic)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: sink is closed")
        if self._single and self.written:
            raise SettingsError(
                f"{self.path} is a single image; write several frames to a pattern such as out.####.exr"
            )
        frame = self._check_frame(frame_linear)
        has_alpha = frame.shape[2] == 4 and self._format not in _NO_ALPHA
        if self.image_dtype in _FLOAT_TYPES:
            pixels = np.nan_to_num(frame if has_alpha else frame[:, :, :3], nan=0.0)
        else:
            dtype = np.uint16 if self.image_dtype == "uint16" else np.uint8
            rgb = frame[:, :, :3]
            if has_alpha:
                alpha = np.clip(np.nan_to_num(frame[:, :, 3:4]), 0.0, 1.0)
                with np.errstate(divide="ignore", invalid="ignore"):
                    rgb = np.where(alpha > 0, rgb / np.maximum(alpha, 1e-12), 0.0)
                codes = encode_integers(rgb, self.transfer, dtype)
                a_codes = encode_integers(alpha, "linear", dtype)
                pixels = np.concatenate([codes, a_codes], axis=2)
            else:
                pixels = encode_integers(rgb, self.transfer, dtype)
        channels = ["R", "G", "B", "A"] if has_alpha else ["R", "G", "B"]
        target = self.frame_path(frame_number)
        attributes = {"FramesPerSecond": self.fps_fraction} if self._format == "openexr" else None
        write_image(target, pixels, channels=channels, dtype=self.image_dtype, attributes=attributes)
        self.written.append(target)

    def close(self) -> None:
        """Nothing is pending: each frame is already in place."""
        self._closed = True

    def abort(self) -> None:
        """Keep the finished frames; remove output folders this sink created if empty."""
        self._closed = True
        remove_empty_folders(self._created)
