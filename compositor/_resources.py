"""Where the shipped data lives: ``shaders/`` and ``presets/``.

Both sit at the top level of the repository and are installed as the data packages
``compositor.shaders`` and ``compositor.presets`` (see pyproject.toml), so they are
found the same way from an editable install, a wheel, or a source checkout.
"""

from __future__ import annotations

import os
from functools import cache
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_REPO_ROOT = _PACKAGE_DIR.parent


@cache
def _data_dir(package: str, folder: str) -> Path:
    # Installed (wheel): the data package sits inside compositor/. Source checkout or
    # editable install: the folder at the top of the repository. (importlib.resources is
    # not used: these data packages have no __init__.py, and for such namespace packages
    # it can resolve to an unrelated folder of the same name on sys.path.)
    installed = _PACKAGE_DIR / package.rsplit(".", 1)[-1]
    if installed.is_dir():
        return installed
    return _REPO_ROOT / folder


def user_cache_dir() -> Path:
    """rainify's cache folder: ``$RAINIFY_CACHE``, else ``$XDG_CACHE_HOME/rainify`` (``~/.cache``).

    Holds what is expensive to rebuild and safe to share (content-addressed streak
    databases, input-file digests); it may not exist yet, nor be creatable.
    """
    base = os.environ.get("RAINIFY_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "rainify"
    )
    return Path(base)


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
