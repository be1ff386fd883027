"""Loading the GLSL programs: ``#include "file.glsl"`` lines are replaced by that file."""

from __future__ import annotations

import re

import moderngl

from .._resources import read_shader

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
