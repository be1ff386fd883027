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
