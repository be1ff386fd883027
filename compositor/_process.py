"""Settings of the whole process, applied only in processes rainify owns: the ``rainify``
command and farm workers (a library must not change its host's allocator)."""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: glibc's ``mallopt`` parameter for the number of malloc arenas (``malloc.h``:
#: ``#define M_ARENA_MAX -8``).
_M_ARENA_MAX = -8

#: Malloc arenas of a rainify process. glibc gives threads that allocate at the same time
#: their own arenas (up to 8 per core). A render has several such threads (the frame-prepare
#: thread, the birth-frame threads, llvmpipe's and x264's), each arena grows to its own
#: high-water mark, and memory freed in one is not reused by another. Measured on the
#: 1080p street, 24 frames at 25 mm/h: peak RSS 1517 MiB with glibc's default, 1409 MiB with
#: 2 arenas, at the same wall time.
MALLOC_ARENAS = 2


def limit_malloc_arenas(arenas: int = MALLOC_ARENAS) -> bool:
    """Cap glibc's malloc arenas for the rest of the process (call before threads start).

    Returns whether the cap was set (False off Linux/glibc, where this does nothing).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return mallopt(_M_ARENA_MAX, int(arenas)) == 1
