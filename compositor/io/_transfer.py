"""Transfer functions between encoded (display-referred) code values and scene-linear light.

rainify composites in scene-linear light (docs/design.md §8): every 8/16-bit input is decoded
from its transfer function on read and re-encoded with the same function on write, so
pixels the renderer leaves untouched round-trip to the same code values.

* ``"srgb"`` — the IEC 61966-2-1 piecewise sRGB curve (the *EOTF* on decode, its inverse
  on encode). This is the default for every integer-coded input, video included: the
  BT.709 *OETF* is a camera curve, while what a viewer sees on a display is closer to the
  sRGB/BT.1886 power law, and treating video as sRGB is what most compositors do by
  default (Nuke's default viewer/Read LUT for 8-bit files).
* ``"rec709"`` — ITU-R BT.709-6 item 1.2 OETF, ``V = 1.099 L^0.45 - 0.099`` above
  ``L = 0.018`` and ``4.5 L`` below (with the unrounded constants, see below); decode
  uses its exact inverse.
* ``"linear"`` — identity (EXR, Radiance .hdr and other float formats are linear).

The curves are applied *mirrored* about zero (``f(-x) = -f(x)``), as OpenColorIO's
"mirror" negative style does, so slightly negative values from filtering survive a round
trip instead of being clipped; clipping to [0, 1] happens only when quantising to integers.
"""

from __future__ import annotations

import numpy as np

from ..errors import SettingsError

#: The transfer functions rainify knows.
TRANSFERS: tuple[str, ...] = ("srgb", "rec709", "linear")

#: sRGB (IEC 61966-2-1:1999) breakpoint on the encoded side and the linear side.
SRGB_ENCODED_BREAK: float = 0.04045
SRGB_LINEAR_BREAK: float = 0.0031308
#: sRGB linear-segment slope, offset and exponent (IEC 61966-2-1:1999).
SRGB_SLOPE: float = 12.92
SRGB_OFFSET: float = 0.055
SRGB_GAMMA: float = 2.4

#: BT.709 OETF constants. BT.709-6 prints them rounded (1.099, 0.018), which leaves a
#: 2e-4 jump at the breakpoint so that codes inside it cannot round-trip; these are
#: the exact values that make the two segments meet with equal slope (ITU-R BT.2020-2
#: Table 4, "alpha = 1.09929682680944, beta = 0.018053968510807", the same curve).
REC709_ALPHA: float = 1.09929682680944
REC709_LINEAR_BREAK: float = 0.018053968510807
REC709_SLOPE: float = 4.5
REC709_EXPONENT: float = 0.45
#: Encoded value at the BT.709 breakpoint: 4.5 * beta.
REC709_ENCODED_BREAK: float = REC709_SLOPE * REC709_LINEAR_BREAK


def check_transfer(transfer: str) -> str:
    """Return ``transfer`` if rainify knows it, else raise :class:`SettingsError`."""
    if transfer not in TRANSFERS:
        raise SettingsError(f"unknown transfer function {transfer!r}; choose one of {', '.join(TRANSFERS)}")
    return transfer


def _mirrored(x: np.ndarray, fn) -> np.ndarray:
    x = np.asarray(x)
    if not np.issubdtype(x.dtype, np.floating):
        x = x.astype(np.float32)
    a = np.abs(x)
    return np.copysign(fn(a), x).astype(x.dtype, copy=False)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """Decode sRGB-encoded values to linear light.

    Parameters
    ----------
    x : ndarray, any shape
        Encoded values, nominally in [0, 1] (float; integers are taken as already
        normalised floats).

    Returns
    -------
    ndarray
        Linear values, same shape and float dtype (float32 for non-float input).
    """

    def fn(a):
        return np.where(
            a <= SRGB_ENCODED_BREAK,
            a / SRGB_SLOPE,
            np.power((a + SRGB_OFFSET) / (1.0 + SRGB_OFFSET), SRGB_GAMMA),
        )

    return _mirrored(x, fn)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Encode linear light with the sRGB curve (inverse of :func:`srgb_to_linear`).

    Parameters
    ----------
    x : ndarray, any shape
        Linear values (1.0 = diffuse white); not clipped.

    Returns
    -------
    ndarray
        Encoded values, same shape and float dtype.
    """

    def fn(a):
        return np.where(
            a <= SRGB_LINEAR_BREAK,
            a * SRGB_SLOPE,
            (1.0 + SRGB_OFFSET) * np.power(a, 1.0 / SRGB_GAMMA) - SRGB_OFFSET,
        )

    return _mirrored(x, fn)


def rec709_to_linear(x: np.ndarray) -> np.ndarray:
    """Invert the BT.709 OETF: encoded values to scene-linear light.

    Parameters
    ----------
    x : ndarray, any shape
        BT.709-encoded values in [0, 1] (full range; limited-range video is expanded by
        the YUV->RGB conversion before this is applied).

    Returns
    -------
    ndarray
        Scene-linear values, same shape and float dtype.
    """

    def fn(a):
        return np.where(
            a < REC709_ENCODED_BREAK,
            a / REC709_SLOPE,
            np.power((a + (REC709_ALPHA - 1.0)) / REC709_ALPHA, 1.0 / REC709_EXPONENT),
        )

    return _mirrored(x, fn)


def linear_to_rec709(x: np.ndarray) -> np.ndarray:
    """Apply the BT.709 OETF to scene-linear values (inverse of :func:`rec709_to_linear`).

    Parameters
    ----------
    x : ndarray, any shape
        Scene-linear values.

    Returns
    -------
    ndarray
        Encoded values, same shape and float dtype.
    """

    def fn(a):
        return np.where(
            a < REC709_LINEAR_BREAK,
            a * REC709_SLOPE,
            REC709_ALPHA * np.power(a, REC709_EXPONENT) - (REC709_ALPHA - 1.0),
        )

    return _mirrored(x, fn)


_DECODE = {"srgb": srgb_to_linear, "rec709": rec709_to_linear, "linear": lambda x: x}
_ENCODE = {"srgb": linear_to_srgb, "rec709": linear_to_rec709, "linear": lambda x: x}


def decode(x: np.ndarray, transfer: str) -> np.ndarray:
    """Encoded float values -> linear, with the named transfer function."""
    return _DECODE[check_transfer(transfer)](x)


def encode(x: np.ndarray, transfer: str) -> np.ndarray:
    """Linear float values -> encoded, with the named transfer function."""
    return _ENCODE[check_transfer(transfer)](x)


def decode_integers(codes: np.ndarray, transfer: str) -> np.ndarray:
    """Integer code values (uint8 / uint16) -> linear float32 through a lookup table.

    A table of the 2^bits code values is exact (it is the same function evaluated at
    every code) and an order of magnitude faster than evaluating the power law per pixel.

    Parameters
    ----------
    codes : ndarray of uint8 or uint16, any shape
    transfer : str

    Returns
    -------
    ndarray of float32, same shape
    """
    codes = np.asarray(codes)
    if codes.dtype == np.uint8:
        table = _table(8, transfer)
    elif codes.dtype == np.uint16:
        table = _table(16, transfer)
    else:
        raise TypeError(f"decode_integers needs uint8 or uint16 codes, got {codes.dtype}")
    return table[codes]


_TABLES: dict[tuple[int, str], np.ndarray] = {}


def _table(bits: int, transfer: str) -> np.ndarray:
    key = (bits, check_transfer(transfer))
    if key not in _TABLES:
        top = (1 << bits) - 1
        codes = np.arange(top + 1, dtype=np.float64) / top
        _TABLES[key] = np.asarray(decode(codes, transfer), dtype=np.float32)
    return _TABLES[key]


#: Low mantissa bits dropped when indexing the 8-bit encode table by float32 bit
#: pattern: 2^(32-12) = 1 Mi entries, bins 2^-11 (0.05 %) wide relative to the value.
_U8_TABLE_SHIFT = 12

_U8_ENCODE_TABLES: dict[str, np.ndarray] = {}


def _u8_encode_table(transfer: str) -> np.ndarray:
    """8-bit code for every float32 bit pattern bin (sign, exponent, top 11 mantissa bits).

    Each bin holds the code of its centre. A bin is 0.05 % wide (relative), a code step
    at least 0.9 % (at code 255), so a value gets a code other than the exact rounding
    only within 0.025 % (relative) of a rounding boundary, and then by one code — and
    never at a code's own decoded value, so decode -> encode round-trips every code
    exactly. Negative values and NaN map to 0, values above 1 and +inf to 255.
    """
    if transfer not in _U8_ENCODE_TABLES:
        bits = (np.arange(1 << (32 - _U8_TABLE_SHIFT), dtype=np.uint64) << _U8_TABLE_SHIFT) | (
            1 << (_U8_TABLE_SHIFT - 1)
        )
        centres = bits.astype(np.uint32).view(np.float32)
        with np.errstate(invalid="ignore", over="ignore"):
            encoded = encode(np.nan_to_num(centres, nan=0.0, posinf=1.0, neginf=0.0), transfer)
            codes = np.clip(encoded, 0.0, 1.0) * 255.0 + 0.5
        table = codes.astype(np.uint8)
        # +inf (0x7f800000) shares its bin with NaN payloads, whose centre is a NaN
        table[0x7F800000 >> _U8_TABLE_SHIFT] = 255
        _U8_ENCODE_TABLES[transfer] = table
    return _U8_ENCODE_TABLES[transfer]


def encode_integers(linear: np.ndarray, transfer: str, dtype: type) -> np.ndarray:
    """Linear float values -> integer code values (encode, clip to [0, 1], round).

    Non-finite values become 0 (NaN) or the extremes (+/-inf) before clipping, so a bad
    pixel never aborts a write. 8-bit output goes through a table indexed by the float
    bit pattern (see :func:`_u8_encode_table`; ~8x faster than evaluating the curve,
    identical except within 0.025 % of a rounding boundary); 16-bit output evaluates
    the curve exactly.

    Parameters
    ----------
    linear : ndarray of float, any shape
    transfer : str
    dtype : numpy.uint8 or numpy.uint16

    Returns
    -------
    ndarray of ``dtype``, same shape
    """
    check_transfer(transfer)
    if np.dtype(dtype) == np.uint8:
        x = np.ascontiguousarray(linear, dtype=np.float32)
        return _u8_encode_table(transfer)[x.view(np.uint32) >> _U8_TABLE_SHIFT]
    top = float(np.iinfo(dtype).max)
    x = np.nan_to_num(np.asarray(linear, dtype=np.float32), nan=0.0, posinf=1.0, neginf=0.0)
    encoded = encode(x, transfer)
    np.clip(encoded, 0.0, 1.0, out=encoded)
    encoded *= top
    encoded += 0.5
    return encoded.astype(dtype)
