"""Loading numba's cached kernels before their first call (compositor._numba.load_cached_kernels)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

KERNEL = textwrap.dedent(
    """
    from compositor._numba import njit

    @njit
    def twice(x):
        return 2 * x
    """
)

# one process: compile two signatures into the cache (int64 and float64), or, after the
# load, report what the dispatcher holds and whether a call added an overload
PROBE = textwrap.dedent(
    """
    import sys, json
    sys.path.insert(0, sys.argv[1])
    import probe_kernels
    from compositor._numba import cached_signatures, load_cached_kernels
    if sys.argv[2] == "fill":
        probe_kernels.twice(3); probe_kernels.twice(1.5)
    else:
        found = [str(s) for s in cached_signatures(probe_kernels.twice)]
        loaded = load_cached_kernels({"probe_kernels": ("twice",)})
        before = len(probe_kernels.twice.overloads)
        probe_kernels.twice(2.5); probe_kernels.twice(7)
        print(json.dumps([sorted(found), loaded, before, len(probe_kernels.twice.overloads)]))
    """
)


def _run(tmp_path: Path, what: str) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH", "")])
    out = subprocess.run(
        [sys.executable, "-c", PROBE, str(tmp_path / "src"), what],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


def test_every_cached_signature_is_loaded_before_the_first_call(tmp_path):
    import json

    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "probe_kernels.py").write_text(KERNEL)
    _run(tmp_path, "fill")
    found, loaded, before, after = json.loads(_run(tmp_path, "load"))
    assert found == ["(float64,)", "(int64,)"]
    assert loaded == 2 and before == 2
    assert after == 2  # the calls found both overloads: nothing compiled or loaded at the call


def test_a_changed_kernel_loads_nothing_stale(tmp_path):
    # companion: the index still lists the old function's signatures, but their key (the
    # bytecode's hash) no longer matches, so nothing is loaded and the call compiles anew
    import json

    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "probe_kernels.py").write_text(KERNEL)
    _run(tmp_path, "fill")
    (tmp_path / "src" / "probe_kernels.py").write_text(KERNEL.replace("2 * x", "3 * x"))
    found, loaded, before, after = json.loads(_run(tmp_path, "load"))
    assert (found, loaded, before) == ([], 0, 0)
    assert after == 2


def test_the_render_kernels_exist_and_are_cached_dispatchers():
    from compositor._numba import RENDER_KERNELS

    for module_name, names in RENDER_KERNELS.items():
        module = importlib.import_module(module_name)
        for name in names:
            dispatcher = getattr(module, name, None)
            assert dispatcher is not None, f"{module_name}.{name} is gone: update RENDER_KERNELS"
            assert dispatcher.targetoptions.get("cache") is None or dispatcher._cache is not None
            assert type(dispatcher._cache).__name__ == "FunctionCache", f"{module_name}.{name}: cache=False"
