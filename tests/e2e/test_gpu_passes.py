"""run_job without --aov leaves the rain and splash passes on the GL side: the same beauty."""

from __future__ import annotations

import numpy as np
import pytest
from e2e_helpers import street_job

from compositor.pipeline import FrameRenderer, Scene, render


@pytest.mark.filterwarnings("ignore:.*pixels have no surface")
def test_the_beauty_is_the_same_with_the_passes_left_on_the_gl_side(small_street, tmp_path):
    job = street_job(small_street, tmp_path / "out.####.exr", rain_rate=60.0)
    scene = Scene.load(job)
    probe = FrameRenderer(scene)
    try:
        assert probe._fog_radiance is not None  # the fog layer is exercised too
    finally:
        probe.release()
    read_back = {f.number: f for f in render(scene, [2, 3, 4])}
    on_gpu = {f.number: f for f in render(scene, [2, 3, 4], layers=False)}
    for k in (2, 3, 4):
        assert on_gpu[k].layers == {}
        assert read_back[k].layers["splash"][..., 3].sum() > 1.0  # splashes ...
        assert read_back[k].layers["rain"][..., 3].sum() > 1.0  # ... and streaks drawn
        np.testing.assert_allclose(on_gpu[k].beauty, read_back[k].beauty, rtol=2e-6, atol=2e-6)
    # the comparison has teeth: the next frame's beauty is not within it
    assert np.abs(on_gpu[3].beauty - read_back[2].beauty).max() > 1e-3
