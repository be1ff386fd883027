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

#: OpenBLAS threads of a rainify process. numpy and scipy each load an OpenBLAS, which starts
#: a pool of one thread per core when it loads and lets it spin for ~0.4 s waiting for work,
#: with no BLAS call made: 0.5 s of CPU on the other core of a 2-core machine while the
#: command starts (found in a ``perf`` profile of a 1080p one-frame job, all of it inside the
#: two imports). A render runs its own threads sized to the machine, and its BLAS products
#: ((N, 3) by (3, 3) or (3,)) are memory-bound, so one thread loses nothing.
BLAS_THREADS = 1


def limit_blas_threads(threads: int = BLAS_THREADS) -> bool:
    """Ask numpy's and scipy's OpenBLAS for ``threads`` threads (``OPENBLAS_NUM_THREADS``), for
    a process rainify owns (the ``rainify`` command: call before numpy is imported; spawned
    workers inherit it). A value already in the environment is kept. Returns whether
    ``threads`` applies: False once numpy is loaded, or where the environment says otherwise.
    """
    if "numpy" in sys.modules:
        return False
    os.environ.setdefault("OPENBLAS_NUM_THREADS", str(int(threads)))
    return os.environ["OPENBLAS_NUM_THREADS"] == str(int(threads))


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
    mallopt = _mallopt()
    return mallopt is not None and mallopt(_M_ARENA_MAX, int(arenas)) == 1


#: glibc's ``mallopt`` parameter for the mmap threshold (``malloc.h``:
#: ``#define M_MMAP_THRESHOLD -3``).
_M_MMAP_THRESHOLD = -3

#: Allocations of at least this many bytes get pages of their own (mmap), which go back to
#: the system when freed [B]. glibc's own threshold starts at 128 KiB and rises to the largest
#: block freed so far (up to 32 MiB); after the first frame a render's per-frame arrays (1080p
#: maps of 8-16 MB, droplet positions of 10-30 MB) then come from the heap, where the freed
#: ones stay as free chunks (~200 MiB by the end of a 1080p run). Measured on the 1080p
#: street, 48 frames at 25 mm/h, peak RSS: glibc's default 1264 / 1273 MiB, 8 MiB 1237, 2 MiB
#: 1224, 1 MiB 1191 / 1194, 512 KiB 1191; 128 KiB (nearly every array) had slowed the splash
#: simulation 1.6x with page faults (docs/performance.md). Through the CLI, back to back on a
#: quiet machine: 1257 / 1272 MiB in 43.1 / 36.3 s without, 1202 / 1194 MiB in 45.4 / 37.2 s
#: with 1 MiB.
MALLOC_MMAP_THRESHOLD_BYTES = 1 << 20


def set_mmap_threshold(nbytes: int = MALLOC_MMAP_THRESHOLD_BYTES) -> bool:
    """Fix glibc's mmap threshold at ``nbytes`` for the rest of the process.

    Returns whether it was set (False off Linux/glibc, where this does nothing).
    """
    mallopt = _mallopt()
    return mallopt is not None and mallopt(_M_MMAP_THRESHOLD, int(nbytes)) == 1


def configure_malloc() -> bool:
    """:func:`limit_malloc_arenas` and :func:`set_mmap_threshold`, for a process rainify owns
    (call before threads start); returns whether both were set."""
    return limit_malloc_arenas() & set_mmap_threshold()


def _mallopt():
    """glibc's ``mallopt``, or None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return mallopt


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
