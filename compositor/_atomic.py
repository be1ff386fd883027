"""The one way rainify writes a file: a temporary file beside it, then a rename.

A reader sees the old file or the whole new one, never a partial one, and a failed write
leaves nothing behind: the data goes to a hidden temporary file in the destination's own
folder (same file system), which is renamed onto the destination only once every byte is
written. Every output goes through here: frames and passes (OpenImageIO, through
:func:`atomic_target` with ``staged=True``), videos (PyAV writes the temporary path of
:func:`temp_path_for`, renamed by :func:`commit`), manifests, exports, materials, rigs,
plots, job files and caches (:func:`atomic_write_bytes`).

An ``OSError`` on the way (a full disk, a read-only folder, a quota) becomes one
:class:`~compositor.errors.InputError` naming the destination, ``cannot write (No space
left on device)``, which the CLI reports as one line with exit status 2.

Kept free of heavy imports, so the pure-numpy splash model can use it.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import InputError

#: Bytes copied per ``os.write`` when a staged file is moved into the destination folder.
_COPY_CHUNK_BYTES = 1 << 20


def temp_path_for(final: str | os.PathLike) -> str:
    """A unique hidden temporary name beside ``final`` that keeps its extension.

    ``.<stem>.rainify-tmp-<pid>-<token><ext>``: the extension is kept so that libraries
    choosing a format by file name (OpenImageIO, FFmpeg) pick the same format as for the
    final name, and the pid lets the next writer remove what a killed process left
    (``compositor.io._paths.remove_stale_temps``).
    """
    final = os.fspath(final)
    folder, name = os.path.split(final)
    stem, ext = os.path.splitext(name)
    token = f"{os.getpid()}-{secrets.token_hex(4)}"
    return os.path.join(folder, f".{stem}.rainify-tmp-{token}{ext}")


def remove_quietly(path: str | os.PathLike) -> None:
    """Delete ``path`` if it exists; never raises."""
    with contextlib.suppress(OSError):
        os.remove(path)


def write_error(final: str | os.PathLike, exc: OSError) -> InputError:
    """The one-line error of a failed write of ``final`` (``cannot write (No space left on device)``)."""
    reason = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
    return InputError(final, f"cannot write ({reason})")


def commit(tmp: str | os.PathLike, final: str | os.PathLike, *, durable: bool = False) -> None:
    """Move a completely written temporary file onto ``final`` (``os.replace``).

    Parameters
    ----------
    tmp, final : str or os.PathLike
        The temporary file (in ``final``'s folder) and the destination.
    durable : bool
        ``fsync`` the file first (farm manifests: a record must not outlive a crash of the
        machine while the file it vouches for does not).
    """
    if durable:
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    os.replace(tmp, final)


def _write_all(fd: int, data) -> None:
    """``os.write`` until every byte is out: a short write is retried, so a full disk raises
    ENOSPC instead of leaving a short file."""
    view = memoryview(data).cast("B")
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _check_folder(path: Path) -> Path:
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(path, f"output folder {folder} does not exist")
    return folder


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Parameters
    ----------
    path : str or os.PathLike
    data : bytes
    durable : bool
        Also ``fsync`` the file before the rename (see :func:`commit`).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        The destination's folder does not exist, or the write failed (full disk,
        permissions): nothing is left behind, an existing ``path`` is unchanged.
    """
    path = Path(path)
    _check_folder(path)
    tmp = temp_path_for(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        try:
            _write_all(fd, data)
        finally:
            os.close(fd)
        commit(tmp, path, durable=durable)
    except OSError as exc:
        remove_quietly(tmp)
        raise write_error(path, exc) from exc
    except BaseException:
        remove_quietly(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, *, durable: bool = False) -> Path:
    """UTF-8 text (newlines as given) version of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"), durable=durable)


@contextlib.contextmanager
def atomic_target(final: str | os.PathLike, *, staged: bool = False) -> Iterator[str]:
    """Yield a temporary path for a library to write; on success move it onto ``final``.

    Parameters
    ----------
    final : str or os.PathLike
        The destination.
    staged : bool
        The library writes into memory (a ``memfd`` on Linux, else a file in the system's
        temporary folder), and rainify copies the bytes into the destination folder with
        checked writes before the rename. For libraries that do not report a failed write:
        OpenImageIO's PNG writer returns success on a full disk and leaves a short file
        (measured on a 100 kB tmpfs), which a plain temporary file would have renamed into
        place.

    Raises
    ------
    InputError
        ``OSError`` while writing, copying or renaming (disk full, permissions), naming
        ``final``; the temporary files are removed and an existing ``final`` is unchanged.
    """
    final = os.fspath(final)
    tmp = temp_path_for(final)
    stage_fd, stage_path = (None, None)
    try:
        if staged:
            stage_fd, stage_path = _memory_file(os.path.splitext(final)[1])
            yield stage_path
            _copy_into(stage_path, tmp)
        else:
            yield tmp
        commit(tmp, final)
    except OSError as exc:
        remove_quietly(tmp)
        raise write_error(final, exc) from exc
    except BaseException:
        remove_quietly(tmp)
        raise
    finally:
        if stage_fd is not None:
            os.close(stage_fd)
            if not stage_path.startswith("/proc/"):
                remove_quietly(stage_path)


def _memory_file(ext: str) -> tuple[int, str]:
    """(fd, path) of an empty scratch file that lives in memory where the OS allows it."""
    if hasattr(os, "memfd_create") and sys.platform.startswith("linux") and os.path.isdir("/proc/self/fd"):
        fd = os.memfd_create("rainify-stage", os.MFD_CLOEXEC)
        return fd, f"/proc/self/fd/{fd}"
    fd, path = tempfile.mkstemp(prefix=".rainify-stage-", suffix=ext)
    return fd, path


def _copy_into(stage_path: str, tmp: str) -> None:
    """Copy the staged bytes into the new file ``tmp`` with checked writes."""
    with open(stage_path, "rb") as src:
        out = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        try:
            while chunk := src.read(_COPY_CHUNK_BYTES):
                _write_all(out, chunk)
        finally:
            os.close(out)
