"""Loading the GLSL programs: ``#include "file.glsl"`` lines are replaced by that file.

Each pass builds its own programs next to its code (:mod:`compositor.gl.streaks`,
:mod:`~compositor.gl.droplets`, :mod:`~compositor.gl.sheets`, :mod:`~compositor.gl.composite`);
:func:`camera_program` gives the three instanced passes the camera uniforms they share.
"""

from __future__ import annotations

import re

import moderngl

from .._resources import read_shader
from ..scene.camera import Intrinsics
from ._prep import MAX_SPREAD_ALPHA, MIN_SPLAT_RADIUS_PX, NEAR_PLANE_M

_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.MULTILINE)


def shader_source(name: str, _depth: int = 0) -> str:
    """The text of shader ``name`` with its ``#include`` lines expanded (recursively)."""
    if _depth > 8:
        raise RuntimeError(f"shader include nesting too deep at {name}")
    text = read_shader(name)
    return _INCLUDE.sub(lambda m: shader_source(m.group(1), _depth + 1), text)


def build_program(
    ctx: moderngl.Context, vertex: str, fragment: str, defines: dict[str, int] | None = None
) -> moderngl.Program:
    """Compile and link ``shaders/<vertex>`` + ``shaders/<fragment>``.

    ``defines`` become ``#define NAME VALUE`` lines right after the fragment shader's
    ``#version`` line (compile-time specialisation).
    """
    fragment_src = shader_source(fragment)
    if defines:
        version, _, rest = fragment_src.partition("\n")
        lines = "".join(f"#define {k} {int(v)}\n" for k, v in defines.items())
        fragment_src = f"{version}\n{lines}{rest}"
    return ctx.program(vertex_shader=shader_source(vertex), fragment_shader=fragment_src)


def set_uniform(program: moderngl.Program, name: str, value) -> None:
    """Set a uniform if the linker kept it (unused uniforms are optimised away)."""
    if name in program:
        program[name].value = value


def camera_program(
    ctx: moderngl.Context, vertex: str, fragment: str, intrinsics: Intrinsics
) -> moderngl.Program:
    """:func:`build_program` with the uniforms every instanced pass shares set once.

    The camera (focal lengths, their inverses, principal point, image size), the minimum
    splat radius, the spreading limit and the near plane of :mod:`compositor.gl._prep`, and
    the texture units: the scene depth on unit 0, the pass's texture or sprite on unit 1.
    """
    prog = build_program(ctx, vertex, fragment)
    w, h = int(intrinsics.width), int(intrinsics.height)
    set_uniform(prog, "u_focal_px", (float(intrinsics.fx), float(intrinsics.fy)))
    set_uniform(prog, "u_inv_focal_px", (1.0 / intrinsics.fx, 1.0 / intrinsics.fy))
    set_uniform(prog, "u_centre_px", (float(intrinsics.cx), float(intrinsics.cy)))
    set_uniform(prog, "u_size_px", (float(w), float(h)))
    set_uniform(prog, "u_min_radius_px", MIN_SPLAT_RADIUS_PX)
    set_uniform(prog, "u_max_spread_alpha", MAX_SPREAD_ALPHA)
    set_uniform(prog, "u_near_m", NEAR_PLANE_M)
    set_uniform(prog, "u_depth", 0)
    set_uniform(prog, "u_texture", 1)
    set_uniform(prog, "u_sprite", 1)
    return prog
