"""The passes (AOVs) as OpenEXR files a compositor reads as they are (``--aov``, issue 18).

Layout (channel names as Nuke, Natron and OpenImageIO name layers)
----------------------------------------------------------------
* ``R, G, B, A``: the beauty, unprefixed, with A = 1 (the plate is opaque), so a reader that
  takes the base RGBA as the image shows the beauty.
* ``rain.R, rain.G, rain.B, rain.A``: the rain layer (streaks and the rain fog), premultiplied,
  scene-linear; ``rain.A`` is its coverage.
* ``splash.R, splash.G, splash.B, splash.A``: droplets, crowns and the sub-pixel droplets'
  point energies, premultiplied; ``splash.A`` its coverage.
* ``depth.Z``: the planar depth [m] the render used for occlusion, holes (sky) filled with
  the renderer's "no surface" depth (``NO_SURFACE_DEPTH_M``, 3e38); always 32-bit float.

Every layer carries its own alpha, so no reader takes a layer for alpha 0. A layer whose
alpha exceeds 1 (overlapping additive droplets) is normalised as the renderer's composite
does (``rgba /= a``), so Nuke's ``Merge (over)`` of the passes in the render's order, front
first (``rain over (splash over plate)``), reproduces the beauty: ``docs/nuke.md``.

``parts="single"`` (default) writes one part with all channels (what every EXR reader,
Nuke's Read included, reads as layers); ``parts="multi"`` writes one part per layer, named
``rgba``, ``rain``, ``splash``, ``depth``, with the same full channel names (Nuke reads the
parts as layers; readers that see only the first part see the beauty).

Header: the data window is the full frame (display window = data window), plus
``pixelAspectRatio``, ``framesPerSecond`` (rational) and ``oiio:ColorSpace`` = the working
space (:data:`WORKING_COLORSPACE`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from fractions import Fraction

import numpy as np
import OpenImageIO as oiio

from ..errors import SettingsError
from ._paths import atomic_target, library_reason

#: The working space of the composite: scene-linear light with Rec.709 / sRGB primaries (the
#: plate decoded through its transfer function, docs/design.md §8). OpenImageIO's canonical name
#: (``ocio://default`` resolves it to "Linear Rec.709 (sRGB)").
WORKING_COLORSPACE: str = "lin_rec709_scene"

#: ``--aov-parts`` values.
AOV_PARTS: tuple[str, ...] = ("single", "multi")

#: ``--aov-precision`` values: the passes' pixel type (depth.Z is always float).
AOV_PRECISIONS: tuple[str, ...] = ("half", "float")

#: Layers of an AOV file, in order: (part name, channel prefix).
_LAYERS = (("rgba", ""), ("rain", "rain."), ("splash", "splash."))


def normalised_layer(rgba: np.ndarray) -> np.ndarray:
    """(H, W, 4) float32 premultiplied layer with alpha > 1 normalised (``rgba / a``), as the
    renderer's composite does before its "over" (``shaders/composite.frag``)."""
    out = np.array(rgba, np.float32, copy=True)
    a = out[..., 3:4]
    big = a > 1.0
    np.divide(out, a, out=out, where=np.broadcast_to(big, out.shape))
    return out


def filled_depth(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) float32: the depth the renderer uses for occlusion, holes (NaN, inf, <= 0) filled
    with its "no surface" depth (``Renderer.set_scene_depth``)."""
    from ..gl.targets import occlusion_depth

    return occlusion_depth(depth_m)


def aov_channels(
    beauty: np.ndarray, layers: Mapping[str, np.ndarray], depth_filled_m: np.ndarray
) -> list[tuple[str, list[str], np.ndarray]]:
    """(part name, channel names, (H, W, C) float32 pixels) of each part, in file order.

    Parameters
    ----------
    beauty : (H, W, 3) float
        Scene-linear composite.
    layers : mapping with "rain" and "splash", (H, W, 4) float
        Premultiplied passes.
    depth_filled_m : (H, W) float
        The depth the render used [m].
    """
    h, w = beauty.shape[:2]
    base = np.concatenate([np.asarray(beauty, np.float32), np.ones((h, w, 1), np.float32)], axis=2)
    parts = []
    for part, prefix in _LAYERS:
        pixels = base if part == "rgba" else normalised_layer(layers[part])
        parts.append((part, [prefix + c for c in ("R", "G", "B", "A")], pixels))
    parts.append(("depth", ["depth.Z"], np.asarray(depth_filled_m, np.float32).reshape(h, w, 1)))
    return parts


def _spec(w: int, h: int, names: list[str], formats: list, attributes: dict) -> oiio.ImageSpec:
    spec = oiio.ImageSpec(w, h, len(names), oiio.FLOAT)
    spec.channelnames = tuple(names)
    spec.channelformats = tuple(formats)
    if "A" in names:
        spec.alpha_channel = names.index("A")
    spec.attribute("compression", "zip")
    for key, value in attributes.items():
        if isinstance(value, Fraction):
            spec.attribute(key, oiio.TypeDesc("rational2i"), (value.numerator, value.denominator))
        else:
            spec.attribute(key, value)
    return spec


def write_aov_exr(
    path: str | os.PathLike,
    beauty: np.ndarray,
    layers: Mapping[str, np.ndarray],
    depth_filled_m: np.ndarray,
    *,
    parts: str = "single",
    precision: str = "half",
    fps: Fraction | float | None = None,
    pixel_aspect: float = 1.0,  # assumption: square-pixel plates (the sources do not report one)
    colorspace: str = WORKING_COLORSPACE,
) -> None:
    """Write one frame's passes (module docstring), atomically.

    Parameters
    ----------
    path : str or PathLike
        Destination ``.exr``.
    beauty : (H, W, 3) float
    layers : mapping "rain", "splash" -> (H, W, 4) float
    depth_filled_m : (H, W) float
    parts : {"single", "multi"}
    precision : {"half", "float"}
        Pixel type of the beauty and the passes.
    fps : Fraction or float, optional
        Frame rate for ``framesPerSecond``.
    pixel_aspect : float
    colorspace : str
        ``oiio:ColorSpace`` of the colour channels.

    Raises
    ------
    SettingsError
        Not an ``.exr`` path, or an unknown ``parts`` / ``precision``.
    InputError
        The file cannot be written.
    """
    path = os.fspath(path)
    if not path.lower().endswith(".exr"):
        raise SettingsError(f"--aov {path}: the passes are written as OpenEXR; use a .exr path")
    if parts not in AOV_PARTS:
        raise SettingsError(f"--aov-parts must be one of {', '.join(AOV_PARTS)}, got {parts!r}")
    if precision not in AOV_PRECISIONS:
        raise SettingsError(f"--aov-precision must be one of {', '.join(AOV_PRECISIONS)}, got {precision!r}")
    pixel_type = oiio.HALF if precision == "half" else oiio.FLOAT
    h, w = beauty.shape[:2]
    attributes: dict = {"PixelAspectRatio": float(pixel_aspect), "oiio:ColorSpace": colorspace}
    if fps is not None:
        attributes["FramesPerSecond"] = Fraction(fps).limit_denominator(100_000)
    channel_parts = aov_channels(beauty, layers, depth_filled_m)

    def formats(names):
        return [oiio.FLOAT if n == "depth.Z" else pixel_type for n in names]

    if parts == "single":
        names = [n for _, ns, _ in channel_parts for n in ns]
        pixels = [np.concatenate([p for _, _, p in channel_parts], axis=2)]
        specs = [_spec(w, h, names, formats(names), attributes)]
    else:
        specs, pixels = [], []
        for part, ns, p in channel_parts:
            spec = _spec(w, h, ns, formats(ns), attributes)
            spec.attribute("name", part)
            specs.append(spec)
            pixels.append(p)
    with atomic_target(path) as tmp:
        out = oiio.ImageOutput.create(path)
        opened = out is not None and (out.open(tmp, specs) if len(specs) > 1 else out.open(tmp, specs[0]))
        if not opened:
            message = out.geterror() if out is not None else oiio.geterror()
            raise OSError(0, library_reason(message, tmp))
        ok, message = True, ""
        try:
            for i, (spec, p) in enumerate(zip(specs, pixels, strict=True)):
                if i > 0 and not out.open(tmp, spec, "AppendSubimage"):
                    ok, message = False, out.geterror()
                    break
                if not out.write_image(np.ascontiguousarray(p, np.float32)):
                    ok, message = False, out.geterror()
                    break
        finally:
            closed = out.close()
        if not ok or not closed:
            raise OSError(0, library_reason(message or out.geterror(), tmp))


def read_aov_exr(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every channel of every part of an AOV file: channel name -> (H, W) float32."""
    path = os.fspath(path)
    channels: dict[str, np.ndarray] = {}
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise OSError(0, library_reason(oiio.geterror(), path))
    try:
        sub = 0
        while inp.seek_subimage(sub, 0):
            spec = inp.spec()
            pixels = inp.read_image(sub, 0, 0, spec.nchannels, oiio.FLOAT)
            pixels = np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels)
            for i, name in enumerate(spec.channelnames):
                channels[name] = pixels[..., i]
            sub += 1
    finally:
        inp.close()
    return channels
