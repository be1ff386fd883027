"""Still images through OpenImageIO: reading (any format it knows) and atomic writing.

Every still-image read and write in rainify goes through here (issue 2: "OpenImageIO
for every still-image format"). Alpha is always handled *as stored*: OpenImageIO would
otherwise premultiply PNG/TIFF alpha on read and un-premultiply on write, which corrupts
label masks and makes reads depend on the format; rainify keeps those decisions in the
frame sinks, where the meaning of the channels is known.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import OpenImageIO as oiio

from ..errors import InputError, SettingsError
from ._paths import atomic_target, check_input_file, library_reason
from ._transfer import check_transfer, decode_integers

#: JPEG quality rainify writes (OpenImageIO "Compression" = "jpeg:<q>").
JPEG_QUALITY: int = 95

#: Pixel types each writable format stores, best first (others are converted).
_FORMAT_TYPES: dict[str, tuple[str, ...]] = {
    "openexr": ("half", "float"),
    "png": ("uint8", "uint16"),
    "jpeg": ("uint8",),
    "tiff": ("uint8", "uint16", "half", "float"),
    "hdr": ("float",),
    "targa": ("uint8",),
    "bmp": ("uint8",),
}

#: OpenImageIO base type -> the type name rainify reads it as (anything else: "float").
_STORED_AS = {oiio.UINT8: "uint8", oiio.UINT16: "uint16", oiio.HALF: "half", oiio.FLOAT: "float"}

_FLOAT_FORMATS = frozenset({"half", "float", "double"})


@dataclass(frozen=True)
class ImageInfo:
    """What an image file holds, from its header.

    Attributes
    ----------
    path : str
    width, height : int
        Size in pixels.
    channels : tuple of str
        Channel names as stored (``("R", "G", "B")``, ``("Y",)``, ``("depth.Z",)``...).
    pixel_type : str
        OpenImageIO's name of the stored type: ``"uint8"``, ``"uint16"``, ``"half"``,
        ``"float"``...
    format_name : str
        OpenImageIO's format name (``"openexr"``, ``"png"``, ``"jpeg"``...).
    """

    path: str
    width: int
    height: int
    channels: tuple[str, ...]
    pixel_type: str
    format_name: str

    @property
    def is_float(self) -> bool:
        """Whether pixels are stored as floating point (scene-linear by convention)."""
        return self.pixel_type in _FLOAT_FORMATS


def _config() -> oiio.ImageSpec:
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    return config


def _open(path: str | os.PathLike, what: str) -> oiio.ImageInput:
    path = check_input_file(path, what)
    inp = oiio.ImageInput.open(path, _config())
    if inp is None:
        raise InputError(path, f"cannot read {what}: {library_reason(oiio.geterror(), path)}")
    return inp


def _info_of(path: str, inp: oiio.ImageInput) -> ImageInfo:
    spec = inp.spec()
    return ImageInfo(
        path=path,
        width=int(spec.width),
        height=int(spec.height),
        channels=tuple(spec.channelnames),
        pixel_type=str(spec.format),
        format_name=str(inp.format_name()),
    )


def image_info(path: str | os.PathLike, *, what: str = "image") -> ImageInfo:
    """Read an image's header.

    Raises
    ------
    InputError
        Missing, unreadable, empty, or not an image OpenImageIO can read.
    """
    inp = _open(path, what)
    try:
        return _info_of(os.fspath(path), inp)
    finally:
        inp.close()


def _channel_indices(info: ImageInfo, channels: Sequence[str] | None, what: str) -> list[int]:
    if channels is None:
        return list(range(len(info.channels)))
    idx = []
    for name in channels:
        if name not in info.channels:
            raise InputError(
                info.path,
                f"{what} has no channel {name!r}; it has {', '.join(info.channels)}",
            )
        idx.append(info.channels.index(name))
    return idx


def read_image_raw(
    path: str | os.PathLike,
    *,
    channels: Sequence[str] | None = None,
    what: str = "image",
) -> np.ndarray:
    """Read an image keeping its stored pixel type.

    Parameters
    ----------
    path : str or PathLike
    channels : sequence of str, optional
        Channel names to return, in this order (default: all, as stored).
    what : str
        What the file is, for error messages.

    Returns
    -------
    (H, W, C) ndarray
        uint8, uint16, float16 or float32 (other stored types are read as float32),
        alpha as stored (never premultiplied).

    Raises
    ------
    InputError
        The file is missing, unreadable, corrupt, or lacks a requested channel.
    """
    return read_image_with_info(path, channels=channels, what=what)[1]


def read_image_with_info(
    path: str | os.PathLike,
    *,
    channels: Sequence[str] | None = None,
    what: str = "image",
) -> tuple[ImageInfo, np.ndarray]:
    """Read an image and its header in one open (see :func:`read_image_raw`).

    Parameters
    ----------
    path : str or PathLike
    channels : sequence of str, optional
        Channel names to return, in this order (default: all, as stored).
    what : str
        What the file is, for error messages.

    Returns
    -------
    info : ImageInfo
        The header (all stored channels, also when ``channels`` picks some).
    pixels : (H, W, C) ndarray
        uint8, uint16, float16 or float32 (other stored types are read as float32).
        Alpha is returned as stored (never premultiplied).

    Raises
    ------
    InputError
        The file is missing, unreadable, corrupt, or lacks a requested channel.
    """
    path = os.fspath(path)
    inp = _open(path, what)
    try:
        info = _info_of(path, inp)
        idx = _channel_indices(info, channels, what)
        spec = inp.spec()
        stored = _STORED_AS.get(spec.format.basetype, "float")
        pixels = inp.read_image(stored)
        if pixels is None:
            raise InputError(path, f"cannot read {what}: {library_reason(inp.geterror(), path)}")
    finally:
        inp.close()
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if pixels.shape[:2] != (info.height, info.width):
        raise InputError(path, f"cannot read {what}: unexpected pixel layout {pixels.shape}")
    if channels is not None:
        pixels = pixels[:, :, idx]
    return info, np.ascontiguousarray(pixels)


def read_image(
    path: str | os.PathLike,
    *,
    channels: Sequence[str] | None = None,
    transfer: str | None = None,
    what: str = "image",
) -> np.ndarray:
    """Read an image as float32.

    Parameters
    ----------
    path : str or PathLike
    channels : sequence of str, optional
        Channel names to return, in this order (default: all, as stored).
    transfer : {"srgb", "rec709", "linear"}, optional
        If given, decode *integer-coded* images from this transfer function to linear;
        float images are returned as stored either way (they are linear by convention).
        Default: no conversion (integers are normalised to [0, 1]).
    what : str
        What the file is, for error messages.

    Returns
    -------
    (H, W, C) float32 ndarray
    """
    raw = read_image_raw(path, channels=channels, what=what)
    if raw.dtype in (np.uint8, np.uint16):
        if transfer is not None:
            return decode_integers(raw, transfer)
        return raw.astype(np.float32) / np.float32(np.iinfo(raw.dtype).max)
    out = raw.astype(np.float32, copy=False)
    if transfer is not None:
        check_transfer(transfer)  # float images are linear by convention: nothing to undo
    return out


def _default_channels(n: int) -> list[str]:
    return {1: ["Y"], 2: ["Y", "A"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"]}.get(n) or [
        f"channel{i}" for i in range(n)
    ]


def _format_name(path: str) -> str:
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise SettingsError(f"{path}: no image writer for this file extension")
    return str(out.format_name())


def _choose_type(fmt: str, array: np.ndarray, dtype: str | None) -> str:
    allowed = _FORMAT_TYPES.get(fmt)
    if dtype is not None:
        if allowed is not None and dtype not in allowed:
            raise SettingsError(f"{fmt} files cannot store {dtype} pixels; use one of {', '.join(allowed)}")
        return dtype
    natural = {
        np.dtype(np.uint8): "uint8",
        np.dtype(np.uint16): "uint16",
        np.dtype(np.float16): "half",
    }.get(array.dtype, "float")
    if allowed is None or natural in allowed:
        return natural
    if natural == "uint8":
        return "half" if "half" in allowed else allowed[0]
    if natural == "uint16":
        return "float" if "float" in allowed else allowed[-1]
    return allowed[-1]


def _as_writable_array(array: np.ndarray) -> np.ndarray:
    a = np.asarray(array)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3:
        raise ValueError(f"an image must be (H, W) or (H, W, C), got shape {a.shape}")
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    elif a.dtype == np.float64:
        a = a.astype(np.float32)
    elif np.issubdtype(a.dtype, np.integer) and a.dtype not in (np.uint8, np.uint16):
        if a.size and (a.min() < 0 or a.max() > np.iinfo(np.uint16).max):
            raise ValueError(f"integer image values must fit in uint16, got {a.min()}..{a.max()}")
        a = a.astype(np.uint16)
    return np.ascontiguousarray(a)


def write_image(
    path: str | os.PathLike,
    array: np.ndarray,
    *,
    channels: Sequence[str] | None = None,
    dtype: str | None = None,
    attributes: Mapping[str, object] | None = None,
) -> None:
    """Write an image atomically (temporary file in the same folder, then rename).

    Values are written as given: no transfer function is applied, alpha is stored as
    is. Integer arrays written to float formats are normalised by OpenImageIO
    (255 -> 1.0); float arrays written to integer formats are clipped to [0, 1] and scaled.

    Parameters
    ----------
    path : str or PathLike
        Destination; the format comes from the extension.
    array : (H, W) or (H, W, C) ndarray
        uint8, uint16, float16, float32/64, bool, or other integers fitting uint16.
    channels : sequence of str, optional
        Channel names (default Y / Y,A / R,G,B / R,G,B,A by channel count).
    dtype : {"uint8", "uint16", "half", "float"}, optional
        Stored pixel type (default: the array's own where the format allows it;
        float -> "float" in EXR, "uint16" in PNG, "uint8" in JPEG).
    attributes : mapping, optional
        Extra metadata for the header; a :class:`fractions.Fraction` is stored as a
        rational (e.g. ``{"FramesPerSecond": Fraction(24000, 1001)}``).

    Raises
    ------
    InputError
        The destination cannot be written (the message names it; nothing is left behind).
    SettingsError
        Unknown extension or a pixel type the format cannot store.
    """
    path = os.fspath(path)
    a = _as_writable_array(array)
    h, w, c = a.shape
    names = list(channels) if channels is not None else _default_channels(c)
    if len(names) != c:
        raise ValueError(f"{len(names)} channel names for an image with {c} channels")
    fmt = _format_name(path)
    pixel_type = _choose_type(fmt, a, dtype)
    spec = oiio.ImageSpec(w, h, c, pixel_type)
    spec.channelnames = tuple(names)
    spec.attribute("oiio:UnassociatedAlpha", 1)
    if "A" in names:
        spec.alpha_channel = names.index("A")
    for key, value in (attributes or {}).items():
        if isinstance(value, Fraction):
            spec.attribute(key, oiio.TypeDesc("rational2i"), (value.numerator, value.denominator))
        else:
            spec.attribute(key, value)
    if fmt == "jpeg":
        spec.attribute("Compression", f"jpeg:{JPEG_QUALITY}")
    elif fmt == "openexr":
        spec.attribute("compression", "zip")
    # staged: OpenImageIO's PNG writer reports success on a full disk (compositor._atomic)
    with atomic_target(path, staged=True) as tmp:
        out = oiio.ImageOutput.create(path)
        if out is None or not out.open(tmp, spec):
            message = out.geterror() if out is not None else oiio.geterror()
            raise OSError(0, library_reason(message, tmp))
        try:
            ok = out.write_image(a)
            message = "" if ok else out.geterror()
        finally:
            closed = out.close()
        if not ok or not closed:
            raise OSError(0, library_reason(message or out.geterror(), tmp))


def layer_channel_names(key: str, n_channels: int) -> list[str]:
    """Nuke channel names of one layer.

    ``""`` or ``"beauty"`` -> ``R, G, B(, A)``; ``"rain"`` -> ``rain.R, rain.G, rain.B(, rain.A)``;
    a single channel is ``<key>.Y``, or ``<key>`` itself when it already names a channel
    (``"depth.Z"``).
    """
    if n_channels == 1:
        if key in ("", "beauty"):
            return ["Y"]
        return [key] if "." in key else [f"{key}.Y"]
    base = {2: ["Y", "A"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"]}.get(n_channels)
    if base is None:
        raise ValueError(f"layer {key!r} has {n_channels} channels; use 1, 2, 3 or 4")
    if key in ("", "beauty"):
        return base
    return [f"{key}.{c}" for c in base]


def write_exr_layers(
    path: str | os.PathLike,
    layers: Mapping[str, np.ndarray],
    *,
    dtype: str = "half",
) -> None:
    """Write named layers into one multi-channel EXR, atomically, with Nuke's channel names.

    Parameters
    ----------
    path : str or PathLike
        Destination ``.exr``.
    layers : mapping of str to (H, W) or (H, W, C) ndarray
        ``{"rain": rgba}`` -> channels ``rain.R, rain.G, rain.B, rain.A``; the key ``""``
        or ``"beauty"`` -> ``R, G, B(, A)``. All layers must share H and W. Values are
        scene-linear (premultiplied where there is alpha).
    dtype : {"half", "float"}
        Stored pixel type (half by default, as compositing passes usually are).

    Raises
    ------
    InputError
        The destination cannot be written.
    SettingsError
        Not an ``.exr`` path, or an unknown dtype.
    """
    path = os.fspath(path)
    if not path.lower().endswith(".exr"):
        raise SettingsError(f"{path}: AOV layers are written as OpenEXR; use a .exr path")
    if dtype not in ("half", "float"):
        raise SettingsError(f"{path}: EXR layers are 'half' or 'float', got {dtype!r}")
    if not layers:
        raise ValueError("write_exr_layers needs at least one layer")
    names: list[str] = []
    planes: list[np.ndarray] = []
    shape = None
    for key, array in layers.items():
        a = np.asarray(array, dtype=np.float32)
        if a.ndim == 2:
            a = a[:, :, None]
        if shape is None:
            shape = a.shape[:2]
        elif a.shape[:2] != shape:
            raise ValueError(f"layer {key!r} is {a.shape[:2]}, the others are {shape}")
        names.extend(layer_channel_names(key, a.shape[2]))
        planes.append(a)
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate channel names in layers: {names}")
    write_image(path, np.concatenate(planes, axis=2), channels=names, dtype=dtype)
