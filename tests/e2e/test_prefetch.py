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


def _rendered_alone(scene, number, background):
    """Frame ``number`` drawn by a renderer of its own (streaks on the CPU), nothing prepared."""
    fresh = FrameRenderer(scene, streak_raster="cpu")
    try:
        return fresh.render(number, background)
    finally:
        fresh.release()


def test_a_drawn_frames_streak_buffer_is_reused_and_its_inputs_draw_again(small_street, tmp_path):
    """With the streaks rasterised on the CPU (gl._raster), prepare draws them into a recycled
    (H, W, 4) buffer: drawing the frame hands it back, the next frame's prepare reuses it
    (zeroed), and the first frame's inputs, drawn again, rasterise their segments anew."""
    scene = Scene.load(_job(small_street, tmp_path))
    backgrounds = dict(scene.source.iter_frames([scene.index_of(k) for k in (3, 4)]))
    bg3, bg4 = backgrounds[scene.index_of(3)], backgrounds[scene.index_of(4)]
    expected4 = _rendered_alone(scene, 4, bg4)
    r = FrameRenderer(scene, streak_raster="cpu")
    try:
        inputs3 = r.prepare(3)
        buffer = inputs3.streak_segments.layer
        assert buffer is not None and np.abs(buffer).max() > 0
        first = r.render(3, bg3, inputs3)
        assert inputs3.streak_segments.layer is None  # handed back
        inputs4 = r.prepare(4)
        assert inputs4.streak_segments.layer is buffer  # reused
        again = r.render(3, bg3, inputs3)  # after frame 4's streaks overwrote the buffer
        got4 = r.render(4, bg4, inputs4)
    finally:
        r.release()
    np.testing.assert_array_equal(again.beauty, first.beauty)
    np.testing.assert_array_equal(again.layers["rain"], first.layers["rain"])
    np.testing.assert_array_equal(got4.beauty, expected4.beauty)
    assert np.abs(got4.layers["rain"] - first.layers["rain"]).max() > 0  # another frame's rain


def test_the_streak_buffer_is_held_until_the_plate_is_composited(small_street, tmp_path, monkeypatch):
    """With the composite on the CPU the encoded frame reads the CPU streak layer itself: it is
    handed back for reuse only after the composite. The next frame's prepare, run on the worker
    thread while the composite is in flight (forced here into that moment), must not be given
    it; else frame 3's codes would show frame 4's rain."""
    from compositor.gl import _cpu_composite

    scene = Scene.load(street_job(small_street, tmp_path / "out.mp4", rain_rate=60.0))
    plates = dict(scene.source.iter_codes([scene.index_of(k) for k in (3, 4)]))
    plate3 = plates[scene.index_of(3)]

    def codes_of_3(r):
        return r.render_codes(3, plate3, r.prepare(3), transfer="srgb", dtype=np.uint8)

    alone = FrameRenderer(scene, streak_raster="cpu", composite_on="cpu")  # "auto" under llvmpipe
    try:
        expected = codes_of_3(alone)
    finally:
        alone.release()
    assert (expected != plate3).mean() > 0.01  # rain was drawn

    r = FrameRenderer(scene, streak_raster="cpu", composite_on="cpu")
    kernel, seen = _cpu_composite.over_pixels, []

    def with_the_next_frame_prepared(*args):
        if not seen:
            seen.append(r.prepare(4))  # the worker's next frame, mid-composite
        return kernel(*args)

    monkeypatch.setattr(_cpu_composite, "over_pixels", with_the_next_frame_prepared)
    try:
        got = codes_of_3(r)
        assert seen and seen[0].streak_segments.layer is not None
    finally:
        r.release()
    np.testing.assert_array_equal(got, expected)


def test_the_cpu_and_gl_streak_rasters_give_the_same_frame(small_street, tmp_path):
    """FrameRenderer(streak_raster=...): the rain layer and the beauty of a frame of the
    street, drawn by the capsule shaders and by the CPU kernel, agree to float32 rounding
    (tests/gl/test_raster.py states the bounds); a 5 % brighter streak texture does not."""
    scene = Scene.load(_job(small_street, tmp_path))
    _, background = next(iter(scene.source.iter_frames([scene.index_of(3)])))
    frames = {}
    for raster in ("gl", "cpu"):
        r = FrameRenderer(scene, streak_raster=raster)
        try:
            assert r.renderer.streak_raster == raster
            frames[raster] = r.render(3, background)
        finally:
            r.release()
    gl, cpu = frames["gl"].layers["rain"], frames["cpu"].layers["rain"]
    alpha = gl[..., 3].sum(dtype=np.float64)
    assert alpha > 50.0  # the street's rain covers a visible share of the frame
    assert abs(cpu[..., 3].sum(dtype=np.float64) / alpha - 1.0) < 1e-5
    assert np.abs(cpu.astype(np.float64) - gl).sum() / alpha < 2e-4
    assert np.abs(frames["cpu"].beauty - frames["gl"].beauty).max() < 1e-3
    # companion: the same comparison of a 5 % brighter rain fails
    assert abs(1.05 * cpu[..., :3].sum(dtype=np.float64) / gl[..., :3].sum(dtype=np.float64) - 1.0) > 1e-5


def _depth_sequence_job(scene, tmp_path):
    import shutil

    for n in range(1, 7):
        shutil.copy(scene["depth"], tmp_path / f"depth.{n:04d}.exr")
    import dataclasses

    return dataclasses.replace(_job(scene, tmp_path), depth=str(tmp_path / "depth.####.exr"))


def _count_redraws(monkeypatch):
    """Count the renderer's own CPU rasterisings (a prepared layer it could not use)."""
    from compositor.gl import streaks

    calls = []
    original = streaks.raster_segments

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(streaks, "raster_segments", counted)
    return calls


@pytest.mark.parametrize("stale", [False, True])
def test_a_depth_sequence_frame_drawn_after_the_next_was_prepared_uses_its_own_layer(
    small_street, tmp_path, monkeypatch, stale
):
    """With a depth sequence, frame 3's streak layer is made against frame 3's occlusion depth
    while frames 4 and the births' earlier frames are read: drawing frame 3 then uses the
    prepared layer (its depth is equal to what the GL side draws against, though read
    again), no second raster. The companion gives the layer another depth: the renderer
    rasterises the segments again and draws the same image as a renderer that never
    prepared them."""
    scene = Scene.load(_depth_sequence_job(small_street, tmp_path))
    assert not scene.depth.is_static
    _, background = next(iter(scene.source.iter_frames([scene.index_of(3)])))
    expected = _rendered_alone(scene, 3, background)
    r = FrameRenderer(scene, streak_raster="cpu")
    try:
        inputs3 = r.prepare(3)
        r.prepare(4)
        if stale:
            inputs3.streak_segments.layer = inputs3.streak_segments.layer * 2.0  # a wrong layer ...
            inputs3.streak_segments.layer_depth = (
                inputs3.streak_segments.layer_depth * 1.01
            )  # ... of another depth
        calls = _count_redraws(monkeypatch)
        got = r.render(3, background, inputs3)
    finally:
        r.release()
    assert len(calls) == (1 if stale else 0)
    assert got.layers["rain"][..., 3].sum() > 1.0
    np.testing.assert_array_equal(got.layers["rain"], expected.layers["rain"])


def test_a_streamed_depth_sequence_draws_every_prepared_layer(small_street, tmp_path, monkeypatch):
    scene = Scene.load(_depth_sequence_job(small_street, tmp_path))
    calls = _count_redraws(monkeypatch)
    frames = [f.number for f in render(scene, [1, 2, 3, 4, 5])]
    assert frames == [1, 2, 3, 4, 5]
    if FrameRenderer(scene).renderer.streak_raster == "cpu":
        assert calls == []
