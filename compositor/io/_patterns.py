"""Image-sequence file-name patterns: ``shot.####.exr``, ``shot.%04d.png``, ``shot.@.jpg``.

The one frame-pattern parser of rainify: the image sequences of ``compositor.io``, the
light-sheet frames of ``compositor.splash.rig`` / ``measure`` and the farm all read and write
patterns through :func:`parse_pattern` and :class:`SequencePattern`.

The width a placeholder stands for is fileseq's reading of it
(``fileseq.FileSequence.getPaddingNum`` with ``PAD_STYLE_HASH1``), so ``####``, ``@@@`` and
printf ``%04d`` mean what they mean to every other tool built on fileseq. Where the
placeholder sits is found here, not by ``fileseq.FileSequence``: fileseq takes the frame
number to be the last thing before the extension and does not parse ``shot.####_v2.jpg``
(a name rainify has always accepted), and it reads ``$F4`` and ``<UDIM>``, which rainify does
not (a file named so is a still, as before).

Padding follows the compositing convention (Nuke, Houdini, RV), not fileseq's default
"one ``#`` = four digits":

* a run of N ``#`` means frame numbers zero-padded to N digits (``####`` -> ``0001``);
* a run of N ``@`` is the same (fileseq's "one ``@`` = one digit"), so ``@`` alone means
  unpadded numbers;
* ``%0Nd`` is printf padding to N digits; ``%d`` is unpadded.

Numbers wider than the padding are written in full (frame 12345 of ``####`` is
``12345``), and a file belongs to the pattern only when formatting its number with the
pattern's padding gives back exactly its name, so ``shot.0001.exr`` and ``shot.1.exr``
are never taken for the same frame. Negative frame numbers are allowed (``-0001``).
Frame sets in messages are written in the farm syntax by :mod:`fileseq` (``1-4,8-10``).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import fileseq

from ..errors import SettingsError
from ._paths import canonical, printable

#: The placeholders rainify accepts (a run of ``#``, a run of ``@``, printf ``%d`` / ``%0Nd``).
_TOKEN = re.compile(r"#+|@+|%\d*d")


def placeholder_digits(token: str) -> int:
    """Minimum number of digits a placeholder stands for (1 = unpadded), as fileseq reads it.

    ``#`` and ``@`` count one digit each (``PAD_STYLE_HASH1``); ``%04d`` is 4, ``%d`` 1.
    """
    return max(1, int(fileseq.FileSequence.getPaddingNum(token, pad_style=fileseq.PAD_STYLE_HASH1)))


def is_pattern(path: str | os.PathLike) -> bool:
    """Whether ``path`` names an image sequence (has a frame-number placeholder in its name)."""
    return _TOKEN.search(os.path.basename(os.fspath(path))) is not None


@dataclass(frozen=True)
class SequencePattern:
    """A parsed sequence pattern.

    Attributes
    ----------
    text : str
        The pattern as the user wrote it.
    folder : str
        Folder part ("" for the current folder).
    prefix, suffix : str
        File-name text before and after the frame number.
    padding : int
        Minimum number of digits (1 = unpadded).
    """

    text: str
    folder: str
    prefix: str
    suffix: str
    padding: int

    def format(self, frame: int) -> str:
        """The path of frame number ``frame``."""
        digits = f"{int(frame):0{self.padding}d}" if frame >= 0 else ("-" + f"{-int(frame):0{self.padding}d}")
        return os.path.join(self.folder, f"{self.prefix}{digits}{self.suffix}")

    @property
    def _loose(self) -> re.Pattern:
        return re.compile(re.escape(self.prefix) + r"(-?\d+)" + re.escape(self.suffix) + r"\Z")

    def frame_of_name(self, name: str) -> int | None:
        """Frame number of a file *name* (no folder) in this sequence, or None."""
        m = self._loose.match(name)
        if m is None:
            return None
        frame = int(m.group(1))
        return frame if os.path.basename(self.format(frame)) == name else None

    def matches(self, path: str | os.PathLike) -> bool:
        """Whether ``path`` is one of this sequence's frame files (existing or not)."""
        path = os.fspath(path)
        folder, name = os.path.split(path)
        if canonical(folder or ".") != canonical(self.folder or "."):
            return False
        return self.frame_of_name(name) is not None

    def overlaps(self, other: SequencePattern) -> bool:
        """Whether some file name could belong to both sequences."""
        if canonical(self.folder or ".") != canonical(other.folder or "."):
            return False
        return self.prefix == other.prefix and self.suffix == other.suffix

    def _listing(self) -> list[str]:
        try:
            return os.listdir(self.folder or ".")
        except OSError:
            return []

    def scan(self) -> dict[int, str]:
        """Existing frame files: frame number -> path, sorted by frame number."""
        found = {}
        for name in self._listing():
            frame = self.frame_of_name(name)
            if frame is not None and os.path.isfile(os.path.join(self.folder, name)):
                found[frame] = os.path.join(self.folder, name)
        return dict(sorted(found.items()))

    def near_misses(self, limit: int = 3) -> list[str]:
        """Files with the right prefix/suffix but another padding (for error hints)."""
        loose = self._loose
        names = sorted(n for n in self._listing() if loose.match(n))
        return names[:limit]


def parse_pattern(text: str | os.PathLike) -> SequencePattern:
    """Parse a sequence pattern.

    Raises
    ------
    SettingsError
        No placeholder, or more than one, in the file name.
    """
    text = os.fspath(text)
    folder, name = os.path.split(text)
    tokens = list(_TOKEN.finditer(name))
    if not tokens:
        raise SettingsError(
            f"{printable(text)}: not a sequence pattern (use ####, %04d or @ for the frame number)"
        )
    if len(tokens) > 1:
        raise SettingsError(f"{printable(text)}: more than one frame-number placeholder in the file name")
    tok = tokens[0]
    return SequencePattern(
        text=text,
        folder=folder,
        prefix=name[: tok.start()],
        suffix=name[tok.end() :],
        padding=placeholder_digits(tok.group(0)),
    )


def frame_set_text(frames) -> str:
    """Frame numbers in farm syntax (``1-4,8-10``)."""
    frames = sorted(set(int(f) for f in frames))
    if not frames:
        return "none"
    return str(fileseq.FrameSet(frames))
