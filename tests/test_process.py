"""compositor._process: the settings only rainify's own processes apply."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt is Linux-only")
def test_the_arena_cap_is_accepted_by_glibc_in_a_fresh_process():
    # In a child, so this test process keeps its allocator as it is.
    code = "from compositor._process import limit_malloc_arenas; print(limit_malloc_arenas())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt is Linux-only")
def test_a_large_array_goes_back_to_the_system_once_freed_after_the_mmap_threshold_is_set():
    """With the threshold fixed, a freed 16 MB array leaves the process's resident memory even
    after a larger one (24 MB, under glibc's 32 MiB cap of its own threshold) was freed first:
    glibc's own threshold would have risen to 24 MB and put the 16 MB on the heap. The
    companion, without the setting, keeps it resident."""
    code = (
        "import sys, numpy as np\n"
        "from compositor._process import set_mmap_threshold\n"
        "ok = set_mmap_threshold() if sys.argv[1] == 'set' else True\n"
        "rss = lambda: int([l for l in open('/proc/self/status') if l.startswith('VmRSS:')][0].split()[1])\n"
        "big = np.ones(24 << 20, np.uint8); del big\n"  # raises glibc's own threshold to 24 MB
        "keep = np.ones(1 << 20, np.uint8)\n"  # a small block above what follows, as a render has
        "before = rss(); a = np.ones(16 << 20, np.uint8); b = np.ones(1 << 10, np.uint8); del a\n"
        "print(ok, (rss() - before) // 1024)\n"
    )
    got = {}
    for mode in ("set", "default"):
        out = subprocess.run([sys.executable, "-c", code, mode], capture_output=True, text=True, check=True)
        ok, kept_mib = out.stdout.split()
        assert ok == "True"
        got[mode] = int(kept_mib)
    assert got["set"] < 2  # the 16 MB went back
    assert got["default"] >= 14  # companion: on the heap, under a live block, it stays resident


def _threads_after_importing_blas(prelude: str, env_threads: str | None) -> tuple[str, int]:
    """(OPENBLAS_NUM_THREADS, the process's thread count) in a fresh process that runs
    ``prelude`` and then loads numpy's and scipy's OpenBLAS."""
    import os

    code = (
        f"{prelude}\n"
        "import os, numpy, scipy.linalg\n"
        "print(os.environ.get('OPENBLAS_NUM_THREADS'), len(os.listdir('/proc/self/task')))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if env_threads is not None:
        env["OPENBLAS_NUM_THREADS"] = env_threads
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    value, threads = out.stdout.split()
    return value, int(threads)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="threads counted in /proc/self/task")
def test_the_command_loads_blas_without_a_thread_pool():
    """Importing the command (what ``rainify`` does first) asks OpenBLAS for one thread, so
    loading numpy and scipy starts no BLAS threads: the process has its main thread only."""
    assert _threads_after_importing_blas("import compositor.cli", None) == ("1", 1)


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or (__import__("os").cpu_count() or 1) < 2,
    reason="threads counted in /proc/self/task; OpenBLAS starts no pool on one core",
)
def test_without_the_command_blas_starts_its_pools_and_a_users_setting_is_kept():
    """The companion: a plain import of numpy and scipy starts OpenBLAS's pools (so the test
    above can fail), and a value the user set is left as it is (its pools start too)."""
    value, threads = _threads_after_importing_blas("", None)
    assert value == "None" and threads > 1
    value, threads = _threads_after_importing_blas("import compositor.cli", "2")
    assert value == "2" and threads > 1


def test_the_limit_only_applies_before_numpy_is_loaded():
    code = "import numpy\nfrom compositor._process import limit_blas_threads\nprint(limit_blas_threads())\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
