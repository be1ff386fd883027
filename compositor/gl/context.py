"""The process-wide moderngl context (docs/design.md §8).

One offscreen EGL context per process, created on first use and cached: Mesa llvmpipe on
CPU machines, the GPU's driver where there is one. A context does not survive ``fork``;
worker processes are started with ``spawn`` (docs/design.md §8), and a context found in a
process other than the one that created it is replaced rather than reused.
"""

from __future__ import annotations

import os

import moderngl

from ..errors import RainifyError

#: OpenGL version the shaders need (``#version 330``: texelFetch, integer attributes).
REQUIRED_GL_VERSION: int = 330

_CONTEXT: moderngl.Context | None = None
_CONTEXT_PID: int | None = None


def get_context() -> moderngl.Context:
    """The cached standalone EGL context of this process.

    Returns
    -------
    moderngl.Context

    Raises
    ------
    RainifyError
        If no EGL/OpenGL 3.3 context can be created (no EGL library, no driver).
    """
    global _CONTEXT, _CONTEXT_PID
    if _CONTEXT is not None and _CONTEXT_PID == os.getpid():
        return _CONTEXT
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL_VERSION)
    except Exception as exc:  # moderngl raises plain Exception subclasses from glcontext
        raise RainifyError(
            "cannot create an offscreen OpenGL context through EGL "
            f"({type(exc).__name__}: {str(exc).strip() or 'no details'}); install Mesa's EGL and "
            "DRI drivers (e.g. apt-get install libegl1 libgl1-mesa-dri) or a GPU driver with EGL"
        ) from exc
    _CONTEXT, _CONTEXT_PID = ctx, os.getpid()
    return ctx


#: Substrings of ``GL_RENDERER`` that name a software rasteriser (Mesa's llvmpipe, softpipe,
#: swrast): GL running on the CPU cores the rest of a frame needs.
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast")


def is_software_renderer(ctx: moderngl.Context | None = None) -> bool:
    """Whether ``ctx`` (default the process context) rasterises in software on the CPU."""
    name = str((ctx if ctx is not None else get_context()).info["GL_RENDERER"]).lower()
    return any(s in name for s in SOFTWARE_RENDERERS)


def gl_renderer_name() -> str:
    """The ``GL_RENDERER`` string of the process context (e.g. ``"llvmpipe (LLVM 15...)"``)."""
    return str(get_context().info["GL_RENDERER"])
