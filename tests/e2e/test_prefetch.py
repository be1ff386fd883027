"""The next frame is prepared on a worker thread (compositor.pipeline.render): same pixels."""

from __future__ import annotations

import numpy as np
import pytest
from e2e_helpers import street_job

from compositor.pipeline import FrameRenderer, Scene, render


def _job(scene, tmp_path):
    return street_job(scene, tmp_path / "out.####.exr", rain_rate=60.0)


def test_prepared_inputs_give_the_same_frame_in_any_order(small_street, tmp_path):
    scene = Scene.load(_job(small_street, tmp_path))
    frames = scene.source.iter_frames([scene.index_of(k) for k in (2, 3, 4)])
    backgrounds = dict(zip([2, 3, 4], (bg for _, bg in frames), strict=True))

    alone = FrameRenderer(scene)
    try:
        expected = {k: alone.render(k, backgrounds[k]) for k in (2, 3, 4)}
    finally:
        alone.release()
    assert np.abs(expected[3].layers["splash"]).max() > 0  # splashes are drawn
    assert np.abs(expected[3].layers["rain"]).max() > 0  # and streaks

    other = FrameRenderer(scene)
    try:
        later = other.prepare(4)  # prepared out of order, before frame 3 is rendered
        got3 = other.render(3, backgrounds[3], other.prepare(3))
        got4 = other.render(4, backgrounds[4], later)
    finally:
        other.release()
    for got, k in ((got3, 3), (got4, 4)):
        np.testing.assert_array_equal(got.beauty, expected[k].beauty)
        for name in ("rain", "splash"):
            np.testing.assert_array_equal(got.layers[name], expected[k].layers[name])

    streamed = {f.number: f for f in render(scene, [2, 3, 4])}
    for k in (2, 3, 4):
        np.testing.assert_array_equal(streamed[k].beauty, expected[k].beauty)


def test_inputs_of_another_frame_are_refused(small_street, tmp_path):
    scene = Scene.load(_job(small_street, tmp_path))
    renderer = FrameRenderer(scene)
    try:
        wrong = renderer.prepare(4)
        _, background = next(iter(scene.source.iter_frames([scene.index_of(3)])))
        with pytest.raises(ValueError, match="inputs of frame 4 given for frame 3"):
            renderer.render(3, background, wrong)
    finally:
        renderer.release()
