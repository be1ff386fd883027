"""Frame specs as render farms write them (docs/design.md §9): ``1-100``, ``1001-1100x2``, ``1-10,20-30``.

Parsing is delegated to fileseq's :class:`fileseq.FrameSet`, the parser pipeline tools
already share (OpenCue, Nuke and Houdini wrappers use the same grammar), with a thin
layer that turns every failure into a one-line :class:`~compositor.errors.SettingsError`
and rejects what fileseq tolerates but a frame list cannot mean: sub-frames (``1.5``),
padding characters (``1-10#``), an empty spec and absurdly long ranges.

Grammar (fileseq): comma-separated items, each ``N``, ``A-B`` (either direction),
``A-BxS`` (every S-th frame from A), ``A-ByS`` (the frames ``A-BxS`` leaves out) or
``A-B:S`` (fileseq's "staggered" fill). Frame numbers may be negative.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import fileseq

from ..errors import SettingsError

#: The most frames one spec may name. A farm chunk or a shot is at most a few 10^5 frames;
#: a longer spec is a typo (``1-1000000`` for ``1-100``) that would only allocate memory.
MAX_FRAMES_PER_SPEC = 1_000_000

#: Characters a frame spec may contain: digits, signs/ranges, separators, the three
#: step markers of fileseq, and blanks.
_ALLOWED = re.compile(r"^[0-9,\-xy: \t]*$")


def parse_frame_spec(spec: str) -> list[int]:
    """Frame numbers named by a frame spec, ascending and without repeats.

    Parameters
    ----------
    spec : str
        A frame spec such as ``"1-100"``, ``"1001-1100x2"``, ``"1-10,20-30"`` or ``"7"``.

    Returns
    -------
    list of int
        The frames, sorted ascending, each once. Order in the spec does not matter:
        frame k is a pure function of (inputs, settings, seed, k), so order cannot change pixels.

    Raises
    ------
    SettingsError
        For anything that is not a frame spec, names no frame, names sub-frames, or names
        more than :data:`MAX_FRAMES_PER_SPEC` frames; one line, quoting the spec.
    """
    if not isinstance(spec, str):
        raise SettingsError(f"--frames must be a frame spec such as '1-100', got {spec!r}")
    text = spec.strip()
    shown = _shown(spec)
    if not text:
        raise SettingsError("--frames is empty; give frames such as '1-100', '1001-1100x2' or '1-10,20-30'")
    if not _ALLOWED.match(text):
        bad = sorted({c for c in text if not _ALLOWED.match(c)})
        raise SettingsError(
            f"--frames {shown} contains the characters {''.join(bad)!r}; give whole frames such as "
            "'1-100', '1001-1100x2' or '1-10,20-30'"
        )
    # Bound the size before fileseq expands anything, so '1-999999999999' fails fast.
    total = 0
    for item in text.split(","):
        total += _item_upper_bound(item.strip(), shown)
        if total > MAX_FRAMES_PER_SPEC:
            raise SettingsError(
                f"--frames {shown} names more than {MAX_FRAMES_PER_SPEC} frames; is it a typo?"
            )
    try:
        frame_set = fileseq.FrameSet(text)
        frames = list(frame_set)
    except Exception as exc:  # fileseq raises ParseException, MaxSizeException, ValueError...
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SettingsError(
            f"--frames {shown} does not parse ({reason}); give frames such as "
            "'1-100', '1001-1100x2' or '1-10,20-30'"
        ) from None
    out: set[int] = set()
    for f in frames:
        if int(f) != f:  # pragma: no cover - '.' is already refused above
            raise SettingsError(f"--frames {shown} names the sub-frame {f}; give whole frames")
        out.add(int(f))
    if not out:
        raise SettingsError(f"--frames {shown} names no frame")
    return sorted(out)


def _shown(spec: str, limit: int = 60) -> str:
    """The spec as quoted in an error message: on one line and not too long."""
    text = spec.replace("\n", " ").replace("\r", " ")
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return repr(text)


_ITEM = re.compile(r"^(-?\d+)(?:\s*-\s*(-?\d+)(?:\s*[xy:]\s*(\d+))?)?$")


def _item_upper_bound(item: str, shown: str) -> int:
    """An upper bound of the frames one comma item names (its span), without expanding it."""
    if not item:
        raise SettingsError(f"--frames {shown} has an empty item; give frames such as '1-10,20-30'")
    match = _ITEM.match(item)
    if match is None:
        raise SettingsError(
            f"--frames {shown} does not parse at {item!r}; give frames such as "
            "'1-100', '1001-1100x2' or '1-10,20-30'"
        )
    if match.group(2) is None:
        return 1
    return abs(int(match.group(1)) - int(match.group(2))) + 1


def format_frame_spec(frames: Iterable[int]) -> str:
    """The shortest fileseq spec naming exactly ``frames`` (``[1, 2, 3, 5, 7, 9]`` -> ``'1-3,5-9x2'``).

    Parameters
    ----------
    frames : iterable of int
        Frame numbers (any order, repeats allowed).

    Returns
    -------
    str
        A spec that :func:`parse_frame_spec` turns back into ``sorted(set(frames))``.

    Raises
    ------
    SettingsError
        If ``frames`` is empty or holds a non-integer.
    """
    values = sorted({_as_frame(f) for f in frames})
    if not values:
        raise SettingsError("no frames to format")
    return fileseq.framesToFrameRange(values, sort=True, compress=True)


def _as_frame(value) -> int:
    if isinstance(value, bool) or int(value) != value:
        raise SettingsError(f"frame numbers must be integers, got {value!r}")
    return int(value)


def chunk_frames(frames: Sequence[int], chunk_size: int) -> list[list[int]]:
    """Split frames into consecutive chunks of at most ``chunk_size`` frames.

    Parameters
    ----------
    frames : sequence of int
        Frame numbers; sorted ascending and de-duplicated first.
    chunk_size : int
        Frames per chunk, >= 1.

    Returns
    -------
    list of list of int
        Chunks in ascending order; their concatenation is ``sorted(set(frames))``. All chunks
        hold ``chunk_size`` frames except possibly the last.

    Raises
    ------
    SettingsError
        If ``chunk_size`` is not a positive integer.
    """
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise SettingsError(f"--chunk must be a positive integer, got {chunk_size!r}")
    values = sorted({_as_frame(f) for f in frames})
    return [values[i : i + chunk_size] for i in range(0, len(values), chunk_size)]


def check_frames_in_range(frames: Iterable[int], available: Iterable[int], *, source: str = "input") -> None:
    """Refuse frames the input does not have.

    Parameters
    ----------
    frames : iterable of int
        Requested output frame numbers.
    available : iterable of int
        Frame numbers the input provides (``start_frame + index`` for a video, the
        numbers of an image sequence).
    source : str
        The input's path, named in the message.

    Raises
    ------
    SettingsError
        Naming the missing frames (as a frame spec) and the frames that exist.
    """
    have = {_as_frame(f) for f in available}
    missing = sorted({_as_frame(f) for f in frames} - have)
    if not missing:
        return
    if have:
        exists = f"the input's frames {format_frame_spec(have)}"
    else:
        exists = "the input, which has no frames"
    raise SettingsError(f"{source}: frames {format_frame_spec(missing)} requested, outside {exists}")


def check_depth_covers(
    frames: Iterable[int], available: list[int], n_depth: int, depth: str, *, what: str = "depth"
) -> None:
    """Refuse output frames that a depth (or mask) sequence of ``n_depth`` files has no frame for.

    Depth file i goes with the input's frame index i (``compositor.io.DepthSource``), i.e.
    with output frame ``available[i]``; the message counts in those output frame numbers.

    Parameters
    ----------
    frames : iterable of int
        Output frames to render.
    available : list of int
        The input's output frame numbers, in index order.
    n_depth : int
        Files in the depth sequence.
    depth : str
        The depth pattern, named in the message.
    what : str
        What the sequence holds, for the message (``"depth"``, ``"mask"``).

    Raises
    ------
    InputError
        Naming the frames without depth and the frames the depth covers.
    """
    from ..errors import InputError

    index = {k: i for i, k in enumerate(available)}
    missing = sorted({k for k in frames if index.get(k, -1) >= n_depth})
    if missing:
        raise InputError(
            depth,
            f"has {n_depth} {what} frames, for the input's frames {format_frame_spec(available[:n_depth])}; "
            f"frames {format_frame_spec(missing)} have no {what} (the input has {len(available)} frames, "
            f"{format_frame_spec(available)})",
        )
