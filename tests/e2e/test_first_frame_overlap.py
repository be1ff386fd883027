"""The first frame's set-up overlaps (compositor.pipeline.job._stream): the scene geometry is
built on the prepare worker while the main thread sets up the GL (FrameRenderer.__init__)."""

from __future__ import annotations

import threading

import numpy as np
from e2e_helpers import street_job

from compositor.pipeline import Scene, frame, render, scene


def test_the_geometry_is_built_while_the_renderer_is_set_up(small_street, tmp_path, monkeypatch):
    # FrameRenderer.__init__ waits (up to 60 s) for the geometry: without the overlap the
    # geometry is built only after __init__ returns, the wait times out and the test fails
    built = threading.Event()
    threads = []
    real_build = scene.build_scene_geometry

    def build(*args, **kwargs):
        threads.append(threading.current_thread().name)
        out = real_build(*args, **kwargs)
        built.set()
        return out

    real_init = frame.FrameRenderer.__init__
    overlapped = []

    def init(self, sc):
        overlapped.append(built.wait(timeout=60))
        real_init(self, sc)

    monkeypatch.setattr(scene, "build_scene_geometry", build)
    monkeypatch.setattr(frame.FrameRenderer, "__init__", init)
    job = street_job(small_street, tmp_path / "out.####.exr", rain_rate=60.0)
    sc = Scene.load(job)
    frames = list(render(sc, [2]))
    assert overlapped == [True]
    assert len(threads) == 1 and threads[0].startswith("rainify-prepare")  # built once, on the worker
    assert np.abs(frames[0].layers["splash"]).max() > 0  # and the frame has its splashes
