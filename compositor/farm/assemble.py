"""Turn a finished image sequence into a video (``rainify assemble``).

Farms write frames; a video is made once every chunk is done. The frame rate is taken,
in this order, from ``--fps``, from the ``--audio`` video (the original plate, whose sound
is muxed in) or from the sequence reader's default (with ``--audio``, a ``--fps`` other than
the plate's rate is refused: the sound is muxed unresampled and would drift); the transfer
function of the frames is kept (an sRGB PNG sequence is re-encoded as sRGB, a scene-linear
EXR sequence is encoded as sRGB, as the main command does for linear inputs).
"""

from __future__ import annotations

import os
from fractions import Fraction

from ..errors import InputError, SettingsError


def _fps_fraction(fps: float) -> Fraction:
    """A frame rate as a fraction, recognising the NTSC rates (29.97 -> 30000/1001)."""
    from .. import io

    if not (0.0 < fps <= 1000.0):
        raise SettingsError(f"--fps must be in (0, 1000], got {fps}")
    return io.fps_fraction(fps)


def _close(source) -> None:
    close = getattr(source, "close", None)
    if callable(close):
        close()


def assemble_sequence(
    sequence: str,
    output: str,
    *,
    audio_from: str | None = None,
    fps: float | None = None,
    codec: str = "libx264",
    crf: int = 18,
    frames: str | None = None,
    progress: bool = True,
    start_frame: int = 1,
) -> int:
    """Encode the frames of ``sequence`` into the video ``output``.

    Parameters
    ----------
    sequence : str
        Image-sequence pattern (``shot.####.exr``, ``%04d.png``, ``@``).
    output : str
        Video to write; written to a temporary file and renamed at the end, removed on error
        or Ctrl-C.
    audio_from : str, optional
        Video whose audio is muxed in; also gives the frame rate unless ``fps`` is set.
    fps : float, optional
        Frame rate [frames/s].
    codec : str
        FFmpeg encoder name.
    crf : int
        Constant rate factor.
    frames : str, optional
        Frame spec limiting the frames taken from the sequence.
    progress : bool
        Progress bar on stderr.
    start_frame : int
        Number of the ``audio_from`` video's first frame, as in the render (``--start-frame``):
        frame k of the sequence goes with the audio of the video's frame index
        ``k - start_frame``. The audio is cut to the frames assembled
        (``compositor.io.audio_span_s``): all of it for the whole clip, the matching part for
        a contiguous range, none (with a warning) for frames with gaps or steps.

    Returns
    -------
    int
        Frames written.
    """
    from .. import io
    from .framespec import check_frames_in_range, parse_frame_spec

    if not io.is_pattern(sequence):
        raise InputError(
            sequence, "is not an image-sequence pattern (e.g. shot.####.exr); nothing to assemble"
        )
    if io.is_pattern(output):
        raise SettingsError(f"{output}: assemble writes a video file, not an image sequence")
    for path in (sequence, audio_from):
        if path and os.path.abspath(path) == os.path.abspath(output):
            raise SettingsError(f"{output}: the output path is also an input; refusing to overwrite it")
    source = io.open_source(sequence)
    try:
        numbers = [int(k) for k in source.frame_numbers]
        wanted = numbers
        if frames is not None:
            wanted = parse_frame_spec(frames)
            check_frames_in_range(wanted, numbers, source=sequence)
        indices = [numbers.index(k) for k in wanted]
        rate = None
        has_audio = False
        span = None
        if audio_from is not None:
            plate = io.open_source(audio_from)
            try:
                has_audio = bool(plate.has_audio)
                plate_rate = plate.fps_fraction
                if fps is None:
                    rate = plate_rate
                plate_indices = [k - start_frame for k in wanted]
                n_plate = plate.n_frames
                beyond = [k for k, i in zip(wanted, plate_indices, strict=True) if not 0 <= i < n_plate]
                if has_audio and beyond:
                    raise InputError(
                        audio_from,
                        f"has frames {start_frame}-{start_frame + n_plate - 1} (--start-frame "
                        f"{start_frame}); frame {beyond[0]} of the sequence has no audio there",
                    )
                if has_audio:
                    span = io.audio_span_s(
                        plate_indices,
                        n_plate,
                        plate.fps,
                        plate.start_s,
                        f"--frames {frames}" if frames else sequence,
                    )
            finally:
                _close(plate)
            if not has_audio:
                raise InputError(audio_from, "has no audio track to take (leave out --audio)")
            if span == ():
                has_audio, span = False, None
        if fps is not None:
            rate = _fps_fraction(fps)
            if has_audio and rate != plate_rate:
                # the sound is muxed as it is (no resampling of the audio): a different video
                # rate would put frame k's sound at another frame, drifting over the clip
                raise SettingsError(
                    f"--fps {fps:g} differs from the frame rate of --audio {audio_from} "
                    f"({float(plate_rate):.6g} fps): its sound would drift from the frames; "
                    "leave out --fps (the plate's rate is used) or --audio"
                )
        if rate is None:
            rate = source.fps_fraction
        transfer = source.transfer if source.transfer != "linear" else "srgb"
        sink = io.open_sink(
            output,
            width=source.width,
            height=source.height,
            fps=rate,
            codec=codec,
            crf=crf,
            audio_from=audio_from if has_audio else None,
            audio_span_s=span,
            transfer=transfer,
            protect=[p for p in (sequence, audio_from) if p],
        )
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(indices), unit="frame", desc="assemble", leave=False)
        try:
            for (_index, frame), number in zip(source.iter_frames(indices), wanted, strict=True):
                sink.write(frame, number)
                if bar is not None:
                    bar.update(1)
            sink.close()
        except BaseException:
            sink.abort()
            raise
        finally:
            if bar is not None:
                bar.close()
    finally:
        _close(source)
    return len(indices)
