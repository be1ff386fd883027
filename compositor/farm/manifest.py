"""Which frames of an image-sequence output are finished, and for which settings.

A farm renders a shot chunk by chunk, often more than once (a killed task is retried, a
setting is changed and the shot re-submitted). The manifest lets a re-run skip every frame
already written for the same settings and re-render the others (docs/design.md §9).

Layout: one small JSON record per finished frame, in a hidden folder beside the sequence::

    shot/rain.####.exr            the output pattern
    shot/rain.0001.exr ...        the frames
    shot/.rainify/rain.____.exr-1a2b3c4d/0000000001.json

Process safety without locks: each frame has its own record, written by the one process
that rendered the frame, atomically (temporary file in the same folder, then
``os.replace``), *after* the frame's own files were renamed into place. A process killed at
any point leaves either no record (the frame is re-rendered) or a complete one that
describes complete files. Records name files relative to the sequence's folder, so a shot
folder that is moved or mounted elsewhere keeps its manifest.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
from collections.abc import Iterable

from .._atomic import atomic_write_text, write_error

#: Name of the hidden folder beside a sequence that holds the manifests of its patterns.
MANIFEST_DIRNAME = ".rainify"

_RECORD_VERSION = 1


class FrameManifest:
    """Per-frame completion records of one image-sequence output.

    Parameters
    ----------
    output_pattern : str or os.PathLike
        The output sequence pattern (``shot/rain.####.exr``); only its folder and file name
        are used, to place the records.

    Notes
    -----
    A frame counts as done for a settings hash when its record exists, carries that hash,
    names exactly the expected files, and each file still has the size and modification
    time it had when the frame was marked done (so a file truncated, replaced or deleted
    since is rendered again).
    """

    def __init__(self, output_pattern: str | os.PathLike):
        self.output_pattern = os.fspath(output_pattern)
        pattern_abs = os.path.abspath(self.output_pattern)
        self.sequence_dir = os.path.dirname(pattern_abs)
        base = os.path.basename(pattern_abs)
        safe = re.sub(r"[^A-Za-z0-9._-]", "_", base)[:80]
        digest = hashlib.sha1(base.encode("utf-8", "surrogateescape")).hexdigest()[:8]
        #: Folder of this pattern's records.
        self.directory = os.path.join(self.sequence_dir, MANIFEST_DIRNAME, f"{safe}-{digest}")

    def record_path(self, frame_number: int) -> str:
        """Path of the JSON record of one frame."""
        sign = "m" if frame_number < 0 else ""
        return os.path.join(self.directory, f"{sign}{abs(int(frame_number)):010d}.json")

    # ------------------------------------------------------------------ queries
    def is_done(
        self, frame_number: int, settings_hash: str, expected_paths: Iterable[str | os.PathLike]
    ) -> bool:
        """Whether the frame was finished for these settings and its files are intact.

        Parameters
        ----------
        frame_number : int
            Output frame number.
        settings_hash : str
            ``RenderJob.pixel_hash()`` of the current job.
        expected_paths : iterable of path
            Every file the frame should have (beauty, AOVs); none may be missing.

        Returns
        -------
        bool
        """
        record = self._read(frame_number)
        if record is None or record.get("settings_hash") != settings_hash:
            return False
        if int(record.get("frame", frame_number - 1)) != int(frame_number):
            return False
        files = record.get("files")
        if not isinstance(files, list):
            return False
        recorded = {}
        for entry in files:
            if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
                return False
            recorded[self._absolute(entry["path"])] = entry
        expected = {os.path.abspath(os.fspath(p)) for p in expected_paths}
        if not expected or set(recorded) != expected:
            return False
        for path, entry in recorded.items():
            try:
                st = os.stat(path)
            except OSError:
                return False
            if st.st_size != entry.get("size") or st.st_mtime_ns != entry.get("mtime_ns"):
                return False
        return True

    def done_frames(self, settings_hash: str) -> list[int]:
        """Frame numbers whose records carry ``settings_hash`` (files not re-checked), ascending."""
        out = []
        try:
            names = os.listdir(self.directory)
        except OSError:
            return []
        for name in names:
            if not name.endswith(".json") or name.startswith("."):
                continue
            stem = name[:-5]
            try:
                frame = -int(stem[1:]) if stem.startswith("m") else int(stem)
            except ValueError:
                continue
            record = self._read(frame)
            if record is not None and record.get("settings_hash") == settings_hash:
                out.append(frame)
        return sorted(out)

    # ------------------------------------------------------------------ updates
    def mark_done(self, frame_number: int, settings_hash: str, paths: Iterable[str | os.PathLike]) -> None:
        """Record a finished frame. Call only after every one of its files is in place.

        Parameters
        ----------
        frame_number : int
            Output frame number.
        settings_hash : str
            ``RenderJob.pixel_hash()`` of the job that rendered it.
        paths : iterable of path
            The frame's files (already renamed to their final names).

        Raises
        ------
        FileNotFoundError
            If one of the files does not exist (marking it done would be a lie).
        InputError
            The record cannot be written (full disk, permissions).
        """
        files = []
        for p in paths:
            path = os.path.abspath(os.fspath(p))
            st = os.stat(path)
            files.append({"path": self._relative(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns})
        if not files:
            raise ValueError("mark_done needs at least one file")
        record = {
            "version": _RECORD_VERSION,
            "frame": int(frame_number),
            "settings_hash": str(settings_hash),
            "files": files,
        }
        try:
            os.makedirs(self.directory, exist_ok=True)
        except OSError as exc:  # a full disk, a read-only folder: one line, as for every write
            raise write_error(self.record_path(frame_number), exc) from exc
        atomic_write_text(self.record_path(frame_number), json.dumps(record, sort_keys=True), durable=True)

    def forget(self, frame_number: int) -> None:
        """Drop a frame's record (e.g. before re-rendering it with other settings)."""
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.record_path(frame_number))

    # ------------------------------------------------------------------ internals
    def _read(self, frame_number: int) -> dict | None:
        try:
            with open(self.record_path(frame_number), encoding="utf-8") as fh:
                record = json.load(fh)
        except (OSError, ValueError):
            return None
        return record if isinstance(record, dict) else None

    def _relative(self, path: str) -> str:
        try:
            return os.path.relpath(path, self.sequence_dir)
        except ValueError:  # another drive on Windows
            return path

    def _absolute(self, path: str) -> str:
        return os.path.abspath(os.path.join(self.sequence_dir, path))
