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
