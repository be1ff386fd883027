"""Reading the small TOML files users write (materials, material maps, job files, presets).

One place for the one-line errors every such file gets: missing, a folder, unreadable,
not UTF-8, not TOML (with line and column).
"""

from __future__ import annotations

import os
import tomllib
from typing import Any

from .errors import InputError


def read_toml(path: str | os.PathLike, what: str = "file") -> dict[str, Any]:
    """Parse the TOML file ``path``; ``what`` names the kind of file in the messages.

    Raises
    ------
    InputError
        Naming the file: missing, a folder, unreadable, not UTF-8 text, invalid TOML.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(path, f"no such {what}")
    if os.path.isdir(path):
        raise InputError(path, f"is a folder, not a {what}")
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"is not a UTF-8 text file (byte {exc.start}); a {what} is TOML") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"is not valid TOML: {exc}") from None
