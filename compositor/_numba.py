"""numba for the hot loops, with its compile cache in the user's cache folder.

Kernels are compiled on first use (``@njit(cache=True)``) and the machine code is kept on
disk, so only the first run after an install (or a numba/LLVM upgrade) pays the compile
time. numba's default puts the cache in ``__pycache__`` beside the source, which is not
writable in a system-wide or read-only install; unless the user has set
``NUMBA_CACHE_DIR``, rainify puts it in ``$XDG_CACHE_HOME/rainify/numba`` (by default
``~/.cache/rainify/numba``) instead. Import kernels through this module so that the folder
is chosen before numba reads its configuration.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/rainify/numba``, or ``~/.cache/rainify/numba`` (XDG base directories)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rainify" / "numba"


def _configure_cache() -> str:
    """Set ``NUMBA_CACHE_DIR`` unless the user did; returns the folder in use."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    folder = str(default_cache_dir())
    os.environ["NUMBA_CACHE_DIR"] = folder
    if "numba" in sys.modules:  # imported before compositor: its config was read already
        sys.modules["numba"].config.CACHE_DIR = folder
    return folder


CACHE_DIR = _configure_cache()

import numba  # noqa: E402

#: The decorator of every rainify kernel: compiled once and cached on disk; ``nogil`` so a
#: kernel running on the frame-prepare thread overlaps the GL thread (FrameRenderer.prepare).
#: No fastmath: the kernels must round like the numpy references they are tested against;
#: ``error_model="numpy"``: a division by zero gives inf/NaN as in numpy, not an exception.
njit = numba.njit(cache=True, nogil=True, error_model="numpy")

__all__ = ["CACHE_DIR", "default_cache_dir", "njit", "numba"]
