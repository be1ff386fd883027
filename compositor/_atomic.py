"""Atomic writes of small files (materials, rigs, CSV/PLY exports, farm manifests, plots).

A reader sees the old file or the whole new one, never a partial one, and a failed write
leaves nothing behind: the data goes to a temporary file in the destination's own folder
(same file system), which is then renamed onto the destination. Writers that need a
temporary *path* for a library to write to (PyAV, OpenImageIO) use
``compositor.io._paths.atomic_target`` instead. Kept free of heavy imports, so the pure-numpy
splash model can use it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .errors import InputError


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Parameters
    ----------
    path : str or os.PathLike
    data : bytes
    durable : bool
        Also ``fsync`` the file before the rename (farm manifests: the record must not
        outlive a crash of the machine while the file it vouches for does not).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        The destination's folder does not exist.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(path, f"output folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, *, durable: bool = False) -> Path:
    """UTF-8 text (newlines as given) version of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"), durable=durable)
