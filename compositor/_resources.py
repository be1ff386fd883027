"""Where the shipped data lives: ``shaders/`` and ``presets/``.

Both sit at the top level of the repository and are installed as the data packages
``compositor.shaders`` and ``compositor.presets`` (see pyproject.toml), so they are
found the same way from an editable install, a wheel, or a source checkout.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path

_REPO_ROOT = Path(__file__).resolve().parent.parent


@cache
def _data_dir(package: str, folder: str) -> Path:
    try:
        path = Path(str(resources.files(package)))
        if path.is_dir():
            return path
    except (ModuleNotFoundError, TypeError):
        pass
    return _REPO_ROOT / folder


def shaders_dir() -> Path:
    """The folder holding the GLSL sources."""
    return _data_dir("compositor.shaders", "shaders")


def presets_dir(kind: str | None = None) -> Path:
    """The presets folder, or its sub-folder ``kind`` (``"materials"``, ``"rain"``)."""
    base = _data_dir("compositor.presets", "presets")
    return base / kind if kind else base


def read_shader(name: str) -> str:
    """The text of shader ``name`` (e.g. ``"streak.vert"``)."""
    return (shaders_dir() / name).read_text(encoding="utf-8")
