"""Command templates for render-farm managers, each calling ``rainify render JOB --frames ...``.

``docs/farm.md`` shows these templates in each manager's own job format; the tests expand
every template the way its manager does for one chunk and run the resulting command.

Token substitution, per manager (as the manager performs it for a task of one chunk):

* **OpenCue**: ``#FRAMESPEC#`` becomes the chunk's frames in frame-spec form (``1-10``, or
  ``71,72`` for a short last chunk).
* **Deadline** (CommandLine plugin): ``<STARTFRAME>`` and ``<ENDFRAME>`` become the task's first
  and last frame; so the job's frame list must be a contiguous range (no ``x2`` steps).
* **Tractor**: no frame tokens; the job script holds one ``Task`` per chunk with the frames
  written in (see :func:`tractor_job_script`).
* **Flamenco 3**: a job-type script calls ``frameChunker(frames, chunk_size)`` and gives each
  chunk string to an ``exec`` command's ``args``.
"""

from __future__ import annotations

import shlex
from collections.abc import Sequence

from .framespec import chunk_frames, format_frame_spec

#: The command line of each manager, with the manager's own frame tokens. ``{job}`` is the job
#: file on a path every render node sees; it is quoted for a POSIX shell when filled in.
COMMAND_TEMPLATES = {
    "opencue": "rainify render {job} --frames #FRAMESPEC#",
    "deadline": "rainify render {job} --frames <STARTFRAME>-<ENDFRAME>",
    "tractor": "rainify render {job} --frames {frames}",
    "flamenco": "rainify render {job} --frames {chunk}",
}

MANAGERS = tuple(COMMAND_TEMPLATES)


def expand_command(manager: str, job_path: str, frames: Sequence[int]) -> list[str]:
    """The argv a manager runs for one chunk.

    Parameters
    ----------
    manager : {"opencue", "deadline", "tractor", "flamenco"}
    job_path : str
        The job file.
    frames : sequence of int
        The frames of the chunk (ascending). For Deadline they must be contiguous, as the
        command only receives the first and the last.

    Returns
    -------
    list of str
        The command, starting with ``rainify``.
    """
    if manager not in COMMAND_TEMPLATES:
        raise ValueError(f"unknown farm manager {manager!r}; known: {', '.join(MANAGERS)}")
    frames = sorted(frames)
    if not frames:
        raise ValueError("a chunk needs at least one frame")
    spec = format_frame_spec(frames)
    line = COMMAND_TEMPLATES[manager].replace("{job}", shlex.quote(job_path))
    if manager == "opencue":
        line = line.replace("#FRAMESPEC#", spec)
    elif manager == "deadline":
        if frames != list(range(frames[0], frames[-1] + 1)):
            raise ValueError("Deadline's <STARTFRAME>-<ENDFRAME> can only name a contiguous chunk")
        line = line.replace("<STARTFRAME>", str(frames[0])).replace("<ENDFRAME>", str(frames[-1]))
    elif manager == "tractor":
        line = line.replace("{frames}", spec)
    else:
        line = line.replace("{chunk}", spec)
    return shlex.split(line)


def tractor_job_script(
    job_path: str, frames: Sequence[int], chunk_size: int, *, title: str = "rainify", service: str = "rainify"
) -> str:
    """A Tractor job script (Tcl syntax) with one task per chunk.

    Parameters
    ----------
    job_path : str
        The job file, on a path every blade sees.
    frames : sequence of int
        Every frame of the shot.
    chunk_size : int
        Frames per task.
    title : str
        Job title.
    service : str
        Tractor service key that selects the blades able to run rainify.

    Returns
    -------
    str
        The script, to spool with ``tractor-spool job.alf``.
    """
    lines = [f"Job -title {{{title}}} -subtasks {{"]
    for chunk in chunk_frames(list(frames), chunk_size):
        argv = expand_command("tractor", job_path, chunk)
        spec = format_frame_spec(chunk)
        command = f"RemoteCmd {{{' '.join(_tcl_word(a) for a in argv)}}} -service {{{service}}}"
        lines.append(f"    Task -title {{frames {spec}}} -cmds {{ {command} }}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _tcl_word(word: str) -> str:
    """One word of a Tcl list: braced when it holds blanks or Tcl's special characters."""
    if word and not any(c in word for c in ' \t\n{}[]$"\\;'):
        return word
    if "{" in word or "}" in word or "\\" in word:
        raise ValueError(f"cannot write {word!r} into a Tractor job script; rename the path")
    return "{" + word + "}"
