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
