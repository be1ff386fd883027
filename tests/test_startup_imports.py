"""What a command's start-up imports (issue 17: the first-frame latency of a fresh process)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def _modules_after(statement: str, names: list[str]) -> list[str]:
    code = f"import sys\n{statement}\nprint(' '.join(n for n in {names!r} if n in sys.modules))"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_checking_a_job_does_not_import_scipy_ndimage():
    # compositor.io is imported by RenderJob's checks; scipy.ndimage only blurs an estimated
    # environment map, so it is imported there, not at start-up
    assert _modules_after("import compositor.io", ["scipy.ndimage"]) == []


def test_estimating_an_environment_still_blurs_it():
    # companion: the function-level import is reached: the blur wraps in azimuth (column 31 gets
    # what column 1 gets from the impulse in column 0; 1e-12: one filter, float64 rounding)
    got = _modules_after(
        "import numpy as np\n"
        "from compositor.io._envmap import _blur_latlong\n"
        "img = np.zeros((16, 32, 3)); img[8, 0] = 1.0\n"
        "out = _blur_latlong(img, 2.0)\n"
        "assert out[8, 31, 0] > 0 and np.isclose(out[8, 31, 0], out[8, 1, 0], rtol=1e-12)",
        ["scipy.ndimage"],
    )
    assert got == ["scipy.ndimage"]
