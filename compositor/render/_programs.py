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


def build_program(ctx: moderngl.Context, vertex: str, fragment: str) -> moderngl.Program:
    """Compile and link ``shaders/<vertex>`` + ``shaders/<fragment>``."""
    return ctx.program(vertex_shader=shader_source(vertex), fragment_shader=shader_source(fragment))


def set_uniform(program: moderngl.Program, name: str, value) -> None:
    """Set a uniform if the linker kept it (unused uniforms are optimised away)."""
    if name in program:
        program[name].value = value
