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

import math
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
import numpy as np  # noqa: E402

#: The decorator of every rainify kernel: compiled once and cached on disk; ``nogil`` so a
#: kernel running on the frame-prepare thread overlaps the GL thread (FrameRenderer.prepare).
#: No fastmath: the kernels must round like the numpy references they are tested against;
#: ``error_model="numpy"``: a division by zero gives inf/NaN as in numpy, not an exception.
njit = numba.njit(cache=True, nogil=True, error_model="numpy")

#: :data:`njit` for a small helper of a kernel's inner loop: inlined into its caller by numba
#: itself (``inline="always"``, at numba's IR level), where LLVM's own heuristics left some
#: such helpers as calls that pass every array argument's fields on the stack and count its
#: references (``gl._paths``' deposition at 1080p, 100 mm/h, two threads: 0.390 -> 0.179 s;
#: docs/performance.md, "Issue 17, instruction-level profiles"). numba's cache keys a caller
#: by its own file only: an edit to an inlined helper in another file needs the cache cleared.
njit_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")


# ---------------------------------------------------------------------- inline log and exp
# libm's log and exp are calls LLVM cannot inline or vectorise, and cost 3x these on the
# development machine (5 / 7.5 ns against 1.9 / 2.4 ns per value). Both are the textbook
# reductions (Cody & Waite; e.g. Muller, "Elementary Functions", 2016, ch. 11) with enough
# terms for float64: measured relative error <= 4e-14 (log, x over 1e-304..1e304 and next to
# 1) and <= 1e-14 (exp, |x| < 700) against numpy.
from llvmlite import ir  # noqa: E402
from numba import types  # noqa: E402
from numba.extending import intrinsic  # noqa: E402


@intrinsic
def _f64_bits(typingctx, x):
    """The IEEE-754 bits of a float64, as an int64."""
    if x != types.float64:
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _bits_f64(typingctx, x):
    """The float64 whose IEEE-754 bits are the int64 ``x``."""
    if x != types.int64:
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@intrinsic
def _f32_bits(typingctx, x):
    """The IEEE-754 bits of a float32, as a non-negative int64 (its uint32 word)."""
    if x != types.float32:
        return None

    def codegen(context, builder, sig, args):
        return builder.zext(builder.bitcast(args[0], ir.IntType(32)), ir.IntType(64))

    return types.int64(types.float32), codegen


_LN2_HI = 6.93147180369123816490e-01  # ln 2 split so that k * _LN2_HI is exact (fdlibm)
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.0 / math.log(2.0)
_SQRT2 = math.sqrt(2.0)
_EXP_LIMIT = 700.0  # beyond it 2^k leaves the normal range: libm's exp takes over


@njit
def fast_log(x):
    """Natural log of a positive, normal, finite float64 (no checks: callers guarantee it).

    ``x = m 2^e`` with m in [sqrt(1/2), sqrt(2)); ``log m = 2 atanh(s)``, ``s = (m-1)/(m+1)``,
    |s| <= 0.172, summed to s^15 (the first omitted term is < 3e-14 of the result).
    """
    bits = _f64_bits(x)
    e = ((bits >> 52) & 0x7FF) - 1023
    m = _bits_f64((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)
    if m > _SQRT2:
        m *= 0.5
        e += 1
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    p = 1.0 / 15.0
    p = p * s2 + 1.0 / 13.0
    p = p * s2 + 1.0 / 11.0
    p = p * s2 + 1.0 / 9.0
    p = p * s2 + 1.0 / 7.0
    p = p * s2 + 1.0 / 5.0
    p = p * s2 + 1.0 / 3.0
    ef = np.float64(e)
    return ef * _LN2_HI + (2.0 * s + (2.0 * s * s2 * p + ef * _LN2_LO))


@njit
def fast_exp(x):
    """exp of a float64: ``x = k ln 2 + r``, |r| <= ln(2)/2, Taylor series of e^r to r^11
    (the first omitted term < 7e-15), times 2^k built from its bits; libm beyond |x| = 700."""
    if not (-_EXP_LIMIT < x < _EXP_LIMIT):
        return math.exp(x)
    k = np.rint(x * _INV_LN2)
    r = x - k * _LN2_HI - k * _LN2_LO
    p = 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r + 1.0
    return p * _bits_f64((np.int64(k) + 1023) << 52)


@njit
def stable_key_order(key, n_keys):
    """Indices 0..n-1 sorted by ``key`` (ints in [0, n_keys)), stably: a counting sort (the
    kernels' tile orders, ``gl._paths._tile_order`` and ``gl._raster._tile_order``)."""
    n = key.shape[0]
    start = np.zeros(n_keys + 1, np.int64)
    for i in range(n):
        start[key[i] + 1] += 1
    for c in range(n_keys):
        start[c + 1] += start[c]
    order = np.empty(n, np.int64)
    for i in range(n):
        order[start[key[i]]] = i
        start[key[i]] += 1
    return order


# ---------------------------------------------------------------- loading the cache early
#: The kernels a render calls from Python, by module (their callees are linked into them:
#: loading a caller's cached machine code needs none of theirs). :func:`load_cached_kernels`
#: reads every signature the cache holds of these; ``tests/test_numba_cache.py`` checks that
#: each exists and that a render after the load compiles or loads nothing more.
RENDER_KERNELS: dict[str, tuple[str, ...]] = {
    "compositor.splash._sampler_kernels": ("sample_droplets",),
    "compositor.impacts._kernels": ("landing_ages", "exposure_positions", "crown_sheets"),
    "compositor.gl._paths": ("_tile_order", "_in_order", "_walk"),
    "compositor.gl._occlusion": ("_visible",),
    "compositor.gl._raster": ("_tile_order", "_raster"),
    "compositor.gl._copies": ("_copy_counts", "_write"),
    "compositor.gl._cpu_composite": ("over_pixels",),
    "compositor.rain._kernels": ("slab_streaks",),
    "compositor.scene._normals": ("normals_areas_kernel",),
    "compositor.io._hole_lines": ("line_estimates",),
}


def cached_signatures(dispatcher) -> list[tuple]:
    """The signatures of ``dispatcher`` whose machine code numba's on-disk cache holds for
    this function's current bytecode and this CPU (the keys of its index file that
    ``Dispatcher.compile`` would find; numba's own ``_index_key``)."""
    cache = getattr(dispatcher, "_cache", None)
    index_file = getattr(cache, "_cache_file", None)
    if index_file is None:  # cache=False, or a numba without an index file
        return []
    codegen = dispatcher.targetctx.codegen()
    return [key[0] for key in index_file._load_index() if cache._index_key(key[0], codegen) == key]


def load_cached_kernels(kernels: dict[str, tuple[str, ...]] | None = None) -> int:
    """Load the cached machine code of ``kernels`` (default :data:`RENDER_KERNELS`) now.

    numba otherwise loads a kernel at its first call, in the middle of the first frame (on
    the birth threads, then the GL thread: ~0.4-0.7 s warm on the development machine). Run
    on a thread while the inputs are read, most of it is LLVM linking the object code, which
    releases the GIL (llvmlite's ctypes calls). Signatures the cache does not hold are
    compiled at first call as before; modules not yet imported are imported here.

    Returns
    -------
    int
        The number of signatures loaded.
    """
    import importlib

    loaded = 0
    for module_name, names in (RENDER_KERNELS if kernels is None else kernels).items():
        module = importlib.import_module(module_name)
        for name in names:
            dispatcher = getattr(module, name, None)
            if dispatcher is None or not hasattr(dispatcher, "compile"):
                continue  # renamed: the test of RENDER_KERNELS names it
            for signature in cached_signatures(dispatcher):
                if signature not in dispatcher.overloads:
                    dispatcher.compile(signature)
                    loaded += 1
    return loaded


_LOADER: list = []  # the one loader thread of this process, once started


def start_loading_kernels():
    """:func:`load_cached_kernels` on a daemon thread, once per process; returns the thread.

    The caller imports the kernels' modules first (``compositor.impacts`` and
    ``compositor.splash``), so that the thread imports nothing while the caller imports:
    two threads importing one package's modules can each wait for the other's module lock.
    A failure in the thread (an unreadable cache file) leaves the kernels to load at their
    first call, as without it.
    """
    import threading

    if not _LOADER:
        thread = threading.Thread(target=_load_quietly, name="rainify-kernels", daemon=True)
        _LOADER.append(thread)
        thread.start()
    return _LOADER[0]


def finish_loading_kernels() -> None:
    """Wait for the loader thread of :func:`start_loading_kernels`, if this process started
    one (at most its ~0.5 s): what must not run beside its imports (``compositor._usd``)
    calls this first."""
    if _LOADER:
        _LOADER[0].join()


def _load_quietly() -> None:
    try:
        load_cached_kernels()
    except Exception:  # noqa: BLE001 - a warm-up: the first call loads or compiles instead
        pass


__all__ = [
    "CACHE_DIR",
    "RENDER_KERNELS",
    "cached_signatures",
    "default_cache_dir",
    "fast_exp",
    "fast_log",
    "finish_loading_kernels",
    "load_cached_kernels",
    "njit",
    "numba",
    "stable_key_order",
    "start_loading_kernels",
]
