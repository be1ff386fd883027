"""Settings of the whole process, applied only in processes rainify owns: the ``rainify``
command and farm workers (a library must not change its host's allocator)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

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


#: ``prctl`` option asking the kernel to send a signal when the parent dies
#: (``linux/prctl.h``: ``#define PR_SET_PDEATHSIG 1``).
_PR_SET_PDEATHSIG = 1

#: How often a worker looks whether its parent is still there [s], where the kernel does not
#: tell it (not Linux), and as a second line behind PR_SET_PDEATHSIG (which fires when the
#: parent *thread* that started the worker ends, not the process).
PARENT_POLL_S = 0.5

#: Seconds a worker whose parent is gone has to stop by itself (SIGTERM: the frame in flight
#: is discarded as on Ctrl-C) before it exits hard.
ORPHAN_GRACE_S = 3.0


def exit_with_parent(parent_pid: int) -> None:
    """End this process when the process ``parent_pid`` that started it goes away.

    A farm worker blocked on its task pipe would otherwise wait forever once its driver is
    killed (SIGKILL leaves the driver no chance to stop it), holding hundreds of MB. On
    Linux the kernel sends SIGTERM when the parent dies (``prctl(PR_SET_PDEATHSIG)``);
    everywhere a daemon thread also polls ``os.getppid()`` (a worker is re-parented when
    its parent dies) and sends SIGTERM itself, then exits hard after
    :data:`ORPHAN_GRACE_S` if SIGTERM did not end the process.
    """
    if sys.platform.startswith("linux"):
        try:
            prctl = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True).prctl
            prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(ORPHAN_GRACE_S)
        os._exit(128 + int(signal.SIGTERM))

    # started after prctl, so a parent that died before it is caught by the first poll
    threading.Thread(target=watch, name="rainify-parent-watch", daemon=True).start()
