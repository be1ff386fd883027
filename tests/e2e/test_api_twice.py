"""The Python API keeps working: two renders in one process, and after importing the GL stage.

Run in a fresh interpreter each, because the bug this guards against (a subpackage import
rebinding the package attribute ``compositor.render``) depends on what was imported first.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


@pytest.mark.parametrize("first_import", ["", "import compositor.gl", "from compositor.gl import Renderer"])
def test_two_renders_in_one_process(small_street, tmp_path, first_import):
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(HERE)!r})
        {first_import}
        import numpy as np
        import compositor
        from e2e_helpers import street_job
        scene = {{k: {str(small_street["dir"])!r} + "/" + v for k, v in dict(
            input="street.mp4", depth="depth.exr", mask="mask.png",
            materials="materials.toml", env="env.exr").items()}}
        job = street_job(scene, {str(tmp_path / "out.mp4")!r}, frames="1-2", rain_rate=25.0)
        first = [f.beauty.copy() for f in compositor.render(job)]
        second = [f.beauty.copy() for f in compositor.render(job)]
        assert callable(compositor.render), type(compositor.render)
        assert len(first) == len(second) == 2
        for a, b in zip(first, second):
            assert np.array_equal(a, b)
        # the frames contain rain: the beauty differs from the plate somewhere
        assert float(np.abs(first[0] - first[1]).max()) > 0.0
        print("ok")
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("ok")
