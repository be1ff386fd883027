"""The process EGL context: cached, named, and a clear error when EGL is missing."""

from __future__ import annotations

import moderngl
import numpy as np
import pytest

from compositor.errors import RainifyError
from compositor.gl import Renderer, context, get_context, gl_renderer_name
from compositor.scene.camera import Intrinsics


def test_one_context_per_process(ctx):
    assert get_context() is ctx is get_context()
    name = gl_renderer_name()
    assert isinstance(name, str) and name


def test_missing_egl_is_a_user_error(monkeypatch):
    def no_egl(**kwargs):
        raise Exception("libEGL.so: cannot open shared object file")

    monkeypatch.setattr(context, "_CONTEXT", None)
    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(RainifyError, match="EGL.*libEGL.so"):
        get_context()


def test_released_renderer_refuses_work(ctx):
    r = Renderer(Intrinsics.from_fov(8, 6), ctx)
    r.release()
    r.release()  # idempotent
    with pytest.raises(RuntimeError, match="released"):
        r.set_scene_depth(np.ones((6, 8)))


def test_depth_size_is_checked(renderer):
    from compositor.errors import SettingsError

    with pytest.raises(SettingsError, match="scene depth"):
        renderer.set_scene_depth(np.ones((10, 10)))
