"""Path checks shared by readers and writers: input validation, atomic writes, protection.

Outputs are written to a temporary file in the destination folder and moved into place
with :func:`os.replace` (atomic on POSIX within one file system), so a crash, Ctrl-C or a
full disk never leaves a truncated file under the final name (docs/design.md §9, issues 7 and 13);
that write path is :mod:`compositor._atomic`, whose helpers are re-exported here.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
from collections.abc import Iterable

# the one atomic write path (re-exported: readers and writers import it from here)
from .._atomic import atomic_target, remove_quietly, temp_path_for, write_error  # noqa: F401
from ..errors import InputError, SettingsError


def one_line(message: object) -> str:
    """Collapse a (possibly multi-line) library error message to its first meaningful line."""
    for line in str(message).splitlines():
        line = " ".join(line.split())
        if line:
            return line
    return "unknown error"


def printable(text: object) -> str:
    """``text`` with control characters escaped, so a message stays on one line."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in s)


def library_reason(message: object, path: str | os.PathLike) -> str:
    """A library's error message as one line, without the file name it repeats."""
    text = one_line(message)
    p = os.fspath(path)
    for form in (f' "{p}"', f" '{p}'", f" ({p})", f'"{p}"', f"'{p}'", f"({p})", p):
        text = text.replace(form, "")
    return " ".join(text.split()).strip(" :") or "unknown error"


def check_input_file(path: str | os.PathLike, what: str = "file") -> str:
    """Validate that ``path`` is an existing, readable, non-empty regular file.

    Parameters
    ----------
    path : str or PathLike
    what : str
        What the file is, for the message ("video", "depth", ...).

    Returns
    -------
    str
        ``path`` as a string.

    Raises
    ------
    InputError
        Missing, a directory, unreadable, or empty.
    """
    p = os.fspath(path)
    if not os.path.exists(p):
        raise InputError(p, f"{what} not found")
    if os.path.isdir(p):
        hint = " (for an image sequence give a pattern such as shot.####.exr)" if (what == "video") else ""
        raise InputError(p, f"is a folder, not a {what}{hint}")
    if not os.access(p, os.R_OK):
        raise InputError(p, f"{what} is not readable (check its permissions)")
    if os.path.getsize(p) == 0:
        raise InputError(p, f"{what} is empty (0 bytes)")
    return p


def remove_stale_temps(final: str | os.PathLike, stem_regex: str | None = None) -> list[str]:
    """Delete temporary files of ``final`` left by processes that no longer run.

    A killed render (SIGKILL, power loss) cannot clean up after itself; its hidden
    ``.<name>.rainify-tmp-<pid>-<token><ext>`` stays beside the output. The next
    writer of the same output removes those whose pid is gone (never a live one).

    Parameters
    ----------
    final : str or PathLike
        The output path (for a sequence: any one frame's path).
    stem_regex : str, optional
        Regular expression for the file stem instead of ``final``'s own (a sequence
        passes one matching every frame number).

    Returns
    -------
    list of str
        The files removed.
    """
    final = os.fspath(final)
    folder, name = os.path.split(final)
    stem, ext = os.path.splitext(name)
    stem_re = stem_regex if stem_regex is not None else re.escape(stem)
    pattern = re.compile(
        r"\." + stem_re + re.escape(".rainify-tmp-") + r"(\d+)-[0-9a-f]+" + re.escape(ext) + r"\Z"
    )
    removed = []
    try:
        names = os.listdir(folder or ".")
    except OSError:
        return removed
    for n in names:
        m = pattern.match(n)
        if m and not _pid_alive(int(m.group(1))):
            path = os.path.join(folder, n)
            remove_quietly(path)
            removed.append(path)
    return removed


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def prepare_output_folder(final: str | os.PathLike) -> list[str]:
    """Make sure the folder of ``final`` exists and is writable.

    Missing folders are created (as a render farm's output node does); the ones created
    are returned so that an aborted job can remove them again if they stay empty.

    Raises
    ------
    InputError
        The folder cannot be created or written to.
    """
    final = os.fspath(final)
    folder = os.path.dirname(os.path.abspath(final))
    created: list[str] = []
    missing = []
    probe = folder
    while not os.path.exists(probe):
        missing.append(probe)
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if os.path.exists(probe) and not os.path.isdir(probe):
        raise InputError(final, f"cannot write: {probe} is a file, not a folder")
    for d in reversed(missing):
        try:
            os.mkdir(d)
        except OSError as exc:
            remove_empty_folders(created)
            raise InputError(final, f"cannot create the output folder {d} ({exc.strerror})") from exc
        created.append(d)
    # os.access is not enough (it says yes to root, and not to read-only mounts):
    # create and delete a real file.
    try:
        fd, probe_file = _mkstemp_in(folder)
        os.close(fd)
        os.remove(probe_file)
    except OSError as exc:
        remove_empty_folders(created)
        raise InputError(final, f"the output folder {folder} is not writable ({exc.strerror})") from exc
    return created


def _mkstemp_in(folder: str) -> tuple[int, str]:
    path = os.path.join(folder, f".rainify-write-test-{os.getpid()}-{secrets.token_hex(4)}")
    return os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600), path


def remove_empty_folders(folders: Iterable[str]) -> None:
    """Remove the given folders, deepest first, where they are empty; never raises."""
    for d in sorted(folders, key=len, reverse=True):
        with contextlib.suppress(OSError):
            os.rmdir(d)


def canonical(path: str | os.PathLike) -> str:
    """Absolute, symlink-resolved, case-normalised form of ``path`` for comparisons."""
    return os.path.normcase(os.path.realpath(os.path.abspath(os.path.expanduser(path))))


def check_not_protected(
    output: str | os.PathLike, protect: Iterable[str | os.PathLike | None] | None
) -> None:
    """Refuse an output path (file or sequence pattern) that is one of the inputs.

    Parameters
    ----------
    output : str or PathLike
        Output file or sequence pattern.
    protect : iterable of str or PathLike, optional
        Input files or sequence patterns that must never be written (``None`` entries
        are ignored).

    Raises
    ------
    SettingsError
        The output would overwrite an input.
    """
    from ._patterns import is_pattern, parse_pattern  # local: _patterns imports this module

    out = os.fspath(output)
    out_pattern = parse_pattern(out) if is_pattern(out) else None
    for item in protect or ():
        if item is None:
            continue
        src = os.fspath(item)
        try:
            src_pattern = parse_pattern(src) if is_pattern(src) else None
        except SettingsError:  # not a pattern we can parse: compare it as a plain path
            src_pattern = None
        if out_pattern is None and src_pattern is None:
            same = canonical(src) == canonical(out)
            if not same and os.path.exists(src) and os.path.exists(out):
                with contextlib.suppress(OSError):
                    same = os.path.samefile(src, out)
        elif out_pattern is None:
            same = src_pattern.matches(out)
        elif src_pattern is None:
            same = out_pattern.matches(src)
        else:
            same = out_pattern.overlaps(src_pattern)
        if same:
            raise SettingsError(
                f"the output {printable(out)} is also an input ({printable(src)}); "
                "choose another output path (inputs are never overwritten)"
            )
