"""Job files: a render's inputs and settings saved as TOML (``rainify render JOB.toml``).

A job file is exactly a saved command line of the main command: its keys are the
:class:`~compositor.settings.RenderJob` fields, which map one-to-one to the long options
(``rain_rate = 25.0`` is ``--rain-rate 25``; ``splashes = false`` is ``--no-splashes``;
``rain-rate`` and ``no_splashes = true`` are accepted too). Unknown keys and values of
the wrong type are errors naming the file and the key.

Paths in a job file are relative to the job file's folder (absolute paths stay as they
are), so a shot folder holding its job file can be moved or mounted at another place on
each farm node. :func:`write_job_file` (``rainify job init``) keeps what the user gave: an
absolute path stays absolute (a job file moved elsewhere still finds it), a relative one,
given from the current folder, is rewritten relative to the job file.
"""

from __future__ import annotations

import os
from typing import Any

import tomli_w

from .._tomlfile import read_toml
from ..errors import InputError, SettingsError
from ..settings import RenderJob

#: RenderJob fields holding file paths or sequence patterns (resolved against the job file).
PATH_FIELDS = (
    "input",
    "depth",
    "output",
    "mask",
    "materials",
    "env",
    "camera",
    "aov",
    "drips",
    "export_particles",
    "export_splashes",
)


def load_job_file(path: str | os.PathLike) -> RenderJob:
    """Read and validate a job file.

    Parameters
    ----------
    path : str or os.PathLike
        The TOML job file.

    Returns
    -------
    RenderJob
        With every relative path resolved against the job file's folder.

    Raises
    ------
    InputError
        The file is missing, unreadable, not UTF-8 or not TOML (with line and column).
    SettingsError
        Unknown keys, wrong types, values out of range (``RenderJob.from_dict``).
    """
    path = os.fspath(path)
    data = read_toml(path, "job file")
    for key, value in data.items():
        if isinstance(value, dict):
            raise SettingsError(f"{path}: unexpected table [{key}]; a job file holds plain keys only")
    folder = os.path.dirname(os.path.abspath(path))
    resolved = dict(data)
    for key in list(resolved):
        name = key.replace("-", "_")
        if name in PATH_FIELDS and isinstance(resolved[key], str) and resolved[key]:
            resolved[key] = _resolve(resolved[key], folder)
    return RenderJob.from_dict(resolved, source=path)


def _resolve(value: str, folder: str) -> str:
    expanded = os.path.expanduser(value)
    if os.path.isabs(expanded):
        return expanded
    return os.path.normpath(os.path.join(folder, expanded))


def job_to_toml_dict(job: RenderJob, job_path: str | os.PathLike) -> dict[str, Any]:
    """The mapping a job file holds for ``job``: every set field; relative paths made relative
    to the job file, absolute ones kept.

    Fields that are None (TOML has no null) are left out; they take their defaults when read
    back, which are the same None.
    """
    folder = os.path.dirname(os.path.abspath(os.fspath(job_path)))
    out: dict[str, Any] = {}
    for key, value in job.to_dict().items():
        if value is None:
            continue
        if key in PATH_FIELDS and isinstance(value, str):
            value = _relative(value, folder)
        out[key] = value
    return out


def _relative(value: str, folder: str) -> str:
    if os.path.isabs(os.path.expanduser(value)):
        return value  # what the user gave: it must survive moving the job file
    absolute = os.path.abspath(os.path.expanduser(value))
    try:
        return os.path.relpath(absolute, folder)
    except ValueError:  # another drive (Windows)
        return absolute


def write_job_file(job: RenderJob, path: str | os.PathLike) -> str:
    """Write ``job`` as a TOML job file at ``path``, atomically.

    Parameters
    ----------
    job : RenderJob
    path : str or os.PathLike
        Destination ``.toml``; must not be one of the job's own inputs.

    Returns
    -------
    str
        The path written.

    Raises
    ------
    SettingsError
        ``path`` is one of the job's inputs or outputs.
    InputError
        The folder is not writable.
    """
    from ..io._paths import atomic_target

    path = os.fspath(path)
    target = os.path.abspath(path)
    for key in PATH_FIELDS:
        value = getattr(job, key)
        if value and os.path.abspath(value) == target:
            flag = "--" + key.replace("_", "-")
            raise SettingsError(f"{path}: the job file would overwrite {flag}; choose another name")
    folder = os.path.dirname(target)
    if not os.path.isdir(folder):
        raise InputError(path, f"cannot write: folder {folder} does not exist")
    text = tomli_w.dumps(job_to_toml_dict(job, path))
    with atomic_target(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(
                "# rainify job file: the settings of `rainify INPUT ... -o OUT`"
                " (relative paths are relative to this file)\n"
            )
            fh.write(text)
    return path
