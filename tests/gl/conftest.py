"""Fixtures of the render tests: one EGL context per session (as moderngl's own tests do) and
one renderer for the tiny test camera, reset before each test.

Every renderer fixture is made once per streak raster (``Renderer(streak_raster=...)``: the
capsule shaders, and their CPU kernel ``compositor.gl._raster``), so each streak test checks
both against its reference and invariants (on llvmpipe "auto" is the CPU one). The session
renderer composites where it rasterises (``composite_on``: the shader, or the CPU kernel
``compositor.gl._cpu_composite`` with its CPU-side layers), as "auto" pairs them on llvmpipe,
so the composite tests run on both too."""

from __future__ import annotations

import numpy as np
import pytest

from compositor.gl import Renderer, get_context
from compositor.scene.camera import Intrinsics


@pytest.fixture(scope="session")
def ctx():
    return get_context()


@pytest.fixture(scope="session")
def camera() -> Intrinsics:
    """64x48, 60 deg horizontal field of view (fx = fy = 55.43 px)."""
    return Intrinsics.from_fov(64, 48, 60.0)


@pytest.fixture(scope="session", params=["gl", "cpu"])
def streak_raster(request) -> str:
    """Where the renderer fixtures rasterise streaks (both, one after the other)."""
    return request.param


@pytest.fixture(scope="session")
def _session_renderer(ctx, camera, streak_raster):
    r = Renderer(camera, ctx, streak_raster=streak_raster, composite_on=streak_raster)
    yield r
    r.release()


@pytest.fixture()
def renderer(_session_renderer, camera):
    """The session renderer with no scene surface (every test sets what it needs)."""
    _session_renderer.set_scene_depth(np.full((camera.height, camera.width), np.nan))
    return _session_renderer
