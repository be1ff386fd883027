"""Colour management through OpenColorIO (``--colorspace``, ``--output-colorspace``; issue 18).

The active config is ``$OCIO`` when it is set, else OpenColorIO's built-in ACES *studio*
config (:data:`DEFAULT_CONFIG`: it has the camera spaces plates come in, ARRI LogC, S-Log3,
Camera Rec.709, besides ACEScg / ACEScct and the sRGB / Rec.709 encodings). Any colour space
of the active config (its name or an alias) can be the plate's or the output's.

Working space: rainify composites in scene-linear light with Rec.709 / sRGB primaries (the
environment map, the drop and droplet optics and the streak database all work in it):
the config's colour space named or aliased ``lin_rec709_scene`` / ``lin_rec709`` (the ACES
configs' "Linear Rec.709 (sRGB)"). Assumption: a studio config without such a space is
used through its ``scene_linear`` role.

``srgb``, ``rec709`` and ``linear`` stay aliases of the config's "sRGB Encoded Rec.709 (sRGB)",
"Camera Rec.709" and the working space (:data:`ALIASES`); for those three names the
hand-written transfer functions of :mod:`compositor.io._transfer` run instead of an OCIO
processor, so the GL composite can work on the plate's code values directly.
``tests/io/test_colour.py`` holds them to OCIO's own processor: sRGB and linear within one
code value at 8 and 16 bits (so the config's names of those two spaces take the fast path
too); ``rec709`` within one 8-bit code, but up to 16 16-bit codes (0.03 %) off, because
rainify's BT.709 curve uses the unrounded constants that make its two segments meet
(``compositor.io._transfer``) while the config's "Camera Rec.709" uses BT.709's printed
1.099 / 0.018. So ``rec709`` keeps rainify's curve and the name "Camera Rec.709" goes
through OCIO.
"""

from __future__ import annotations

import difflib
import functools
import os

import numpy as np

from ..errors import InputError, SettingsError

#: The config used when ``$OCIO`` is not set (built into OpenColorIO >= 2.2).
DEFAULT_CONFIG: str = "ocio://studio-config-latest"

#: rainify's transfer names -> the colour space of the ACES configs that is the same transform.
ALIASES: dict[str, str] = {
    "srgb": "sRGB Encoded Rec.709 (sRGB)",
    "rec709": "Camera Rec.709",
    "linear": "Linear Rec.709 (sRGB)",
}

#: Names (or aliases) of the working space, first found wins.
WORKING_SPACE_NAMES: tuple[str, ...] = ("lin_rec709_scene", "lin_rec709", "Linear Rec.709 (sRGB)")


@functools.lru_cache(maxsize=4)
def _load_config(source: str):
    import PyOpenColorIO as ocio

    try:
        return ocio.Config.CreateFromFile(source)
    except Exception as exc:  # OCIO raises its own Exception type for every failure
        where = "$OCIO" if os.environ.get("OCIO") == source else "OCIO config"
        raise InputError(
            source, f"{where}: cannot load the OpenColorIO config ({str(exc).splitlines()[0]})"
        ) from None


def active_config():
    """The active OpenColorIO config: ``$OCIO``, else :data:`DEFAULT_CONFIG`."""
    return _load_config(os.environ.get("OCIO") or DEFAULT_CONFIG)


def _config_label() -> str:
    return os.environ.get("OCIO") or DEFAULT_CONFIG


def working_space() -> str:
    """The config's name of the working space (module docstring)."""
    config = active_config()
    for name in WORKING_SPACE_NAMES:
        cs = config.getColorSpace(name)
        if cs is not None:
            return cs.getName()
    return config.getRoleColorSpace("scene_linear") or config.getColorSpace("scene_linear").getName()


def resolve_colorspace(name: str, flag: str) -> str:
    """The active config's name of colour space ``name`` (a name, an alias, or srgb/rec709/linear).

    Raises
    ------
    SettingsError
        The config has no such colour space; the message names ``flag`` and the closest names.
    """
    config = active_config()
    if name == "linear":
        return working_space()
    candidate = ALIASES.get(name, name)
    cs = config.getColorSpace(candidate)
    if cs is not None:
        return cs.getName()
    known = list(config.getColorSpaceNames())
    pool = known + [a for c in config.getColorSpaces() for a in c.getAliases()] + list(ALIASES)
    lower = {p.lower(): p for p in pool}
    near = difflib.get_close_matches(name.lower(), list(lower), n=3, cutoff=0.4)
    hint = f"; closest: {', '.join(repr(lower[n]) for n in near)}" if near else ""
    raise SettingsError(f"{flag}: unknown colour space {name!r} in the OCIO config {_config_label()}{hint}")


def fast_transfer(name: str, flag: str) -> str | None:
    """The transfer function of :mod:`compositor.io._transfer` that is the same transform as
    colour space ``name`` to the working space ("srgb", "rec709", "linear"), or None."""
    resolved = resolve_colorspace(name, flag)
    if name == "rec709":
        return "rec709"
    for transfer in ("srgb", "linear"):  # the same transform to one 16-bit code (module docstring)
        config = active_config()
        target = working_space() if transfer == "linear" else ALIASES[transfer]
        cs = config.getColorSpace(target)
        if cs is not None and cs.getName() == resolved:
            return transfer
    return None


#: FFmpeg's colour tags (AVCOL_TRC_*, AVCOL_PRI_*) of a video written in a colour space of the
#: built-in ACES configs, by canonical name: what players and Nuke read from the stream. A
#: space FFmpeg has no tag for (ACES AP0/AP1 primaries, camera log curves, gamma 1.8 / 2.6) is
#: tagged "unspecified" (2), never with a wrong curve. BT.1886 and pure gamma 2.4 Rec.709 take
#: the BT.709 tag, as Rec.709 video is conventionally tagged.
_TRC_BT709, _TRC_UNSPECIFIED, _TRC_GAMMA22, _TRC_LINEAR, _TRC_SRGB = 1, 2, 4, 8, 13
_TRC_PQ, _TRC_HLG = 16, 18
_PRI_BT709, _PRI_UNSPECIFIED, _PRI_BT2020, _PRI_P3_D65 = 1, 2, 9, 12
VIDEO_COLOUR_TAGS: dict[str, tuple[int, int]] = {
    "sRGB - Display": (_TRC_SRGB, _PRI_BT709),
    "Gamma 2.2 Rec.709 - Display": (_TRC_GAMMA22, _PRI_BT709),
    "Rec.1886 Rec.709 - Display": (_TRC_BT709, _PRI_BT709),
    "Display P3 - Display": (_TRC_SRGB, _PRI_P3_D65),
    "Gamma 2.6 P3-D65 - Display": (_TRC_UNSPECIFIED, _PRI_P3_D65),
    "Rec.2100-PQ - Display": (_TRC_PQ, _PRI_BT2020),
    "Rec.2100-HLG - Display": (_TRC_HLG, _PRI_BT2020),
    "ST2084-P3-D65 - Display": (_TRC_PQ, _PRI_P3_D65),
    "sRGB Encoded Rec.709 (sRGB)": (_TRC_SRGB, _PRI_BT709),
    "Gamma 2.2 Encoded Rec.709": (_TRC_GAMMA22, _PRI_BT709),
    "Gamma 2.4 Encoded Rec.709": (_TRC_BT709, _PRI_BT709),
    "Gamma 1.8 Encoded Rec.709": (_TRC_UNSPECIFIED, _PRI_BT709),
    "Camera Rec.709": (_TRC_BT709, _PRI_BT709),
    "sRGB Encoded P3-D65": (_TRC_SRGB, _PRI_P3_D65),
    "Linear Rec.709 (sRGB)": (_TRC_LINEAR, _PRI_BT709),
    "Linear P3-D65": (_TRC_LINEAR, _PRI_P3_D65),
    "Linear Rec.2020": (_TRC_LINEAR, _PRI_BT2020),
}


def video_colour_tags(name: str, flag: str) -> tuple[int, int]:
    """(color_trc, color_primaries) FFmpeg tags for a video written in colour space ``name``
    (:data:`VIDEO_COLOUR_TAGS`; another scene-linear space is linear with unspecified
    primaries, anything else unspecified)."""
    resolved = resolve_colorspace(name, flag)
    if resolved in VIDEO_COLOUR_TAGS:
        return VIDEO_COLOUR_TAGS[resolved]
    cs = active_config().getColorSpace(resolved)
    encoding = cs.getEncoding() if cs is not None else ""
    return (_TRC_LINEAR if encoding == "scene-linear" else _TRC_UNSPECIFIED), _PRI_UNSPECIFIED


class ColourProcessor:
    """An OpenColorIO CPU processor from one colour space of the active config to another.

    Parameters
    ----------
    source, destination : str
        Colour space names (resolved by :func:`resolve_colorspace`).
    """

    def __init__(self, source: str, destination: str):
        self.source = source
        self.destination = destination
        self._cpu = active_config().getProcessor(source, destination).getDefaultCPUProcessor()

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) or (N, 3) float -> float32 of the same shape, transformed."""
        out = np.ascontiguousarray(rgb, np.float32).copy()
        self._cpu.applyRGB(out.reshape(-1, 3))
        return out


class ColourManagedSource:
    """A frame source whose frames are converted by an OCIO processor to the working space.

    Wraps a source opened with the identity transfer (integer codes scaled to [0, 1], floats
    as stored); has no code-value path (``has_codes`` False), so the GL composite works on the
    converted float frames.
    """

    has_codes = False

    def __init__(self, source, colorspace: str, flag: str = "--colorspace"):
        self._source = source
        self.colorspace = resolve_colorspace(colorspace, flag)
        self.processor = ColourProcessor(self.colorspace, working_space())
        self.transfer = "linear"

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._source, name)

    def read(self, index: int) -> np.ndarray:
        return self.processor(self._source.read(index))

    def iter_frames(self, indices=None):
        for index, frame in self._source.iter_frames(indices):
            yield index, self.processor(frame)


class ColourManagedSink:
    """A frame sink that converts working-space frames by an OCIO processor before writing.

    Wraps a sink opened with the identity transfer; has no code-value path.
    """

    def __init__(self, sink, colorspace: str, flag: str = "--output-colorspace"):
        self._sink = sink
        self.colorspace = resolve_colorspace(colorspace, flag)
        self.processor = ColourProcessor(working_space(), self.colorspace)
        self.transfer = None  # never equal to a source's transfer: no code-value composite

    def __getattr__(self, name):
        if name.startswith("__") or name == "write_codes":
            raise AttributeError(name)
        return getattr(self._sink, name)

    def write(self, rgb: np.ndarray, number: int) -> None:
        self._sink.write(self.processor(rgb), number)
