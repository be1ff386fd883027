"""Content hashes of a job's input files, for ``RenderJob.pixel_hash`` (the resume key).

A finished frame is skipped on a re-run only if nothing that changes its pixels changed,
and that includes what is *in* the input files, not only their names: the plate, the
depth, the mask, the environment map, the drips, the material map, every material file
and material preset the map names, and the rain preset (issue 13). Files are identified
by their contents (SHA-256), not by their path, so a shot folder that is moved keeps its
manifest, as the manifest's own records do. An input given as a sequence pattern (a plate,
depth or mask sequence: ``mask.####.png``, ``mask.%04d.png``) is hashed over every file the
pattern matches, in frame order, so a change to any frame a job reads changes the key.

Hashing a plate of a thousand EXR frames takes a while, so a file's digest is cached by
(path, size, modification time in ns): in the process (a farm worker rendering several
chunks) and in the user's cache folder (``$RAINIFY_CACHE/input-hashes``, shared by the
tasks of a farm node), and re-read only when the size or mtime changed. Assumption: a file
whose contents change keeps neither its size nor its mtime (ns) — editors, copies and
renders all update the mtime.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path

from ._atomic import atomic_write_text
from ._resources import presets_dir, user_cache_dir

#: Bytes read per update while hashing a file.
_READ_CHUNK_BYTES = 1 << 22

#: (real path, size, mtime_ns) -> SHA-256 hex digest, for this process.
_DIGESTS: dict[tuple[str, int, int], str] = {}

#: Sub-folder of the user cache holding one small JSON per hashed file.
_CACHE_SUBDIR = "input-hashes"


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's contents, cached by (real path, size, mtime_ns).

    Parameters
    ----------
    path : str or os.PathLike
        An existing regular file.

    Returns
    -------
    str
        64 hex digits.
    """
    real = os.path.realpath(os.fspath(path))
    st = os.stat(real)
    key = (real, st.st_size, st.st_mtime_ns)
    digest = _DIGESTS.get(key)
    if digest is None:
        digest = _cached_on_disk(key)
    if digest is None:
        digest = _sha256_file(real)
        _remember_on_disk(key, digest)
    _DIGESTS[key] = digest
    return digest


def _sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_READ_CHUNK_BYTES):
            h.update(chunk)
    return h.hexdigest()


def _cache_entry(real: str) -> Path:
    name = hashlib.sha1(real.encode("utf-8", "surrogateescape")).hexdigest()
    return user_cache_dir() / _CACHE_SUBDIR / f"{name}.json"


def _cached_on_disk(key: tuple[str, int, int]) -> str | None:
    try:
        entry = json.loads(_cache_entry(key[0]).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict):
        return None
    if [entry.get("path"), entry.get("size"), entry.get("mtime_ns")] != list(key):
        return None
    digest = entry.get("sha256")
    return digest if isinstance(digest, str) and len(digest) == 64 else None


def _remember_on_disk(key: tuple[str, int, int], digest: str) -> None:
    """Best effort: a cache that cannot be written only costs a re-read next time."""
    entry = {"path": key[0], "size": key[1], "mtime_ns": key[2], "sha256": digest}
    with contextlib.suppress(Exception):
        path = _cache_entry(key[0])
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(entry))


def digest_of_files(paths: Iterable[str | os.PathLike]) -> str:
    """One digest of several files' contents, in the order given."""
    h = hashlib.sha256()
    for p in paths:
        h.update(file_digest(p).encode())
    return h.hexdigest()


def path_digest(path: str | None) -> str | None:
    """Digest of an input given as a file or a sequence pattern (every file it matches, in
    frame order); None where there is nothing to read (the path is then hashed as given)."""
    if not path:
        return None
    if os.path.isfile(path):
        return file_digest(path)
    from .errors import SettingsError
    from .io._patterns import is_pattern, parse_pattern

    if not is_pattern(path):
        return None
    try:
        found = parse_pattern(path).scan()
    except (SettingsError, OSError):
        return None
    if not found:
        return None
    return digest_of_files(found[k] for k in sorted(found))


def material_map_files(map_path: str) -> list[str]:
    """The material files and presets a material map names (each string in it that is a
    file beside the map or from here, or a material preset's name), sorted."""
    from ._tomlfile import read_toml
    from .errors import RainifyError
    from .splash.model import canonical_name

    try:
        data = read_toml(map_path, "material map")
    except RainifyError:
        return []  # Scene.load reports it
    base = Path(map_path).resolve().parent
    presets = presets_dir("materials")
    found: set[str] = set()

    def visit(value) -> None:
        if isinstance(value, dict):
            for v in value.values():
                visit(v)
        elif isinstance(value, list):
            for v in value:
                visit(v)
        elif isinstance(value, str) and value.strip():
            # the resolution of compositor.scene.materials: beside the map, then as given,
            # then a preset name
            for candidate in (base / value, Path(value), presets / f"{canonical_name(value)}.toml"):
                with contextlib.suppress(OSError, ValueError):
                    if candidate.is_file():
                        found.add(str(candidate.resolve()))
                        return

    visit(data)
    return sorted(found)


def job_input_digests(job) -> dict[str, str]:
    """Content digests of every input file of ``job`` (a :class:`~compositor.settings.RenderJob`).

    Returns
    -------
    dict
        ``{field: digest}`` for the path fields that name existing files (``input``,
        ``depth``, ``mask``, ``materials``, ``env``, ``drips``, ``camera``), plus ``material_files``
        (the files and presets the material map names, or the default material's preset
        without a map) and ``rain_preset`` (the file of ``job.rain``).
    """
    out: dict[str, str] = {}
    for key in ("input", "depth", "mask", "materials", "env", "drips", "camera"):
        digest = path_digest(getattr(job, key))
        if digest is not None:
            out[key] = digest
    if job.materials and os.path.isfile(job.materials):
        out["material_files"] = digest_of_files(material_map_files(job.materials))
    elif job.mask:
        from .scene.materials import DEFAULT_MATERIAL

        default = presets_dir("materials") / f"{DEFAULT_MATERIAL}.toml"
        if default.is_file():
            out["material_files"] = file_digest(default)
    if job.rain:
        preset = Path(job.rain) if job.rain.endswith(".toml") else presets_dir("rain") / f"{job.rain}.toml"
        if preset.is_file():
            out["rain_preset"] = file_digest(preset)
    return out
