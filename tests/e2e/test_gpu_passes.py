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


@pytest.mark.filterwarnings("ignore:.*pixels have no surface")
def test_a_video_plate_is_composited_from_its_codes_to_codes(small_street, tmp_path):
    from compositor.io._transfer import decode_integers, encode_integers

    scene = Scene.load(street_job(small_street, tmp_path / "out.mp4", rain_rate=60.0))
    assert scene.source.has_codes and scene.source.transfer == "srgb"
    renderer = FrameRenderer(scene)
    try:
        for k in (2, 3):
            plate = scene.source.read_codes(scene.index_of(k))
            assert plate.dtype == np.uint8
            inputs = renderer.prepare(k)
            codes = renderer.render_codes(k, plate, inputs, transfer="srgb", dtype=np.uint8)
            beauty = renderer.render(k, decode_integers(plate, "srgb"), inputs, layers=False).beauty
            expected = encode_integers(beauty, "srgb", np.uint8)
            diff = np.abs(codes.astype(int) - expected.astype(int))
            # float32 pow in the shader vs numpy: a code at rounding boundaries (the contract of
            # composite_encoded, tests/gl/test_render_composite.py)
            assert diff.max() <= 1 and (diff > 0).mean() <= 0.01
            assert (codes != plate).mean() > 0.01  # and rain was drawn
            # 16-bit codes out of an 8-bit plate go through the float path
            deep = renderer.render_codes(k, plate, inputs, transfer="srgb", dtype=np.uint16)
            np.testing.assert_array_equal(deep, encode_integers(beauty, "srgb", np.uint16))
    finally:
        renderer.release()


@pytest.mark.filterwarnings("ignore:.*pixels have no surface")
def test_the_cpu_and_gl_composites_give_the_same_frame(small_street, tmp_path):
    """FrameRenderer(composite_on=...): a frame of the street composited by the shader and by the
    CPU kernel (compositor.gl._cpu_composite), as codes and as linear light: a code apart at
    rounding boundaries (the shader's float32 curve against the reference's table), float32
    rounding apart in linear light; the next frame is not within that."""
    scene = Scene.load(street_job(small_street, tmp_path / "out.mp4", rain_rate=60.0))
    plate = scene.source.read_codes(scene.index_of(3))
    linear = scene.source.read(scene.index_of(3))
    codes, beauty = {}, {}
    for where in ("gl", "cpu"):
        renderer = FrameRenderer(scene, composite_on=where)
        try:
            assert renderer.renderer.composite_on == where
            codes[where] = renderer.render_codes(
                3, plate, renderer.prepare(3), transfer="srgb", dtype=np.uint8
            )
            beauty[where] = renderer.render(3, linear, renderer.prepare(3), layers=False).beauty
            if where == "cpu":
                plate4 = scene.source.read_codes(scene.index_of(4))
                other = renderer.render_codes(4, plate4, renderer.prepare(4), transfer="srgb", dtype=np.uint8)
        finally:
            renderer.release()
    diff = np.abs(codes["gl"].astype(int) - codes["cpu"])
    assert diff.max() <= 1 and (diff > 0).mean() <= 0.01
    assert (codes["cpu"] != plate).mean() > 0.01  # rain was drawn
    np.testing.assert_allclose(beauty["cpu"], beauty["gl"], rtol=1e-5, atol=1e-5)
    assert (np.abs(other.astype(int) - codes["cpu"]) > 1).mean() > 0.001
