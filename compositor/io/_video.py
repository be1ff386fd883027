"""Video in and out through PyAV (FFmpeg): streaming decode and encode, audio carried over.

Decode
    The first video stream is decoded one frame at a time; YUV is converted to RGB with
    the matrix and range the stream is tagged with (FFmpeg's defaults when untagged),
    to 8-bit RGB for 8-bit video and 16-bit RGB for deeper video, then decoded from the
    transfer function (default sRGB, see :mod:`compositor.io._transfer`) through a
    lookup table. Frames are addressed by index; reading ascending indices decodes
    sequentially, a jump back or far ahead seeks to the previous key frame.

Encode
    Frames are encoded as they arrive into a hidden temporary file beside the output,
    which :meth:`VideoSink.close` renames into place (so a crash or Ctrl-C never leaves a
    truncated video under the final name). RGB -> YUV uses BT.709 limited range, and the
    stream is tagged BT.709 primaries/matrix with the transfer it was encoded with. The
    time base is 1/fps with the exact Fraction, so 24000/1001 stays 24000/1001.
    yuv420p needs even sizes; for odd sizes yuv444p is chosen instead of padding or
    cropping, so the output keeps the input's exact resolution (H.264 High 4:4:4, which
    FFmpeg, VLC, Nuke and Resolve play; some hardware players do not).
"""

from __future__ import annotations

import contextlib
import math
import os
import warnings
from collections.abc import Iterator, Sequence
from fractions import Fraction

import av
import numpy as np

from .._atomic import commit
from ..errors import InputError, RainifyWarning, SettingsError
from ._frames import FrameSink, FrameSource
from ._paths import (
    check_input_file,
    library_reason,
    one_line,
    prepare_output_folder,
    remove_empty_folders,
    remove_quietly,
    remove_stale_temps,
    temp_path_for,
)
from ._transfer import check_transfer, decode_integers, encode_integers

#: Encoders that take a constant-rate-factor option.
CRF_CODECS: frozenset[str] = frozenset(
    {"libx264", "libx264rgb", "libx265", "libvpx-vp9", "libaom-av1", "libsvtav1"}
)

#: x264's rate-control lookahead [frames] (its own default for preset "medium" is 40, its
#: "faster" preset uses 20, "superfast" 10). Every frame in it holds about 6.4 MiB at 1080p
#: (the frame and its quarter-size planes for the lookahead's motion search), and the
#: lookahead thread competes for the cores. Measured on the 1080p street, 48 frames at crf 18:
#: 40 -> 20: peak RSS 1633 -> 1460 MiB, 52 -> 50 s, the file 9.19 -> 9.18 MB; 20 -> 10
#: (2026-12-18, encoding a rainify render of the street, each in a fresh process): x264's
#: memory 220 -> 156 MiB, PSNR against the frames given 40.549 -> 40.404 dB, the file
#: 6.436 -> 6.386 MB (15: 188 MiB, 40.543 dB); docs/performance.md.
X264_RC_LOOKAHEAD = 10

#: FFmpeg colour tags for what rainify writes (values of the AVCOL_* enums).
_AVCOL_PRI_BT709 = 1
_AVCOL_SPC_BT709 = 1
#: FFmpeg AVCOL_SPC_* matrix tags -> the swscale matrix PyAV names (BT.470BG and
#: SMPTE 170M are both the BT.601 matrix).
_SWS_MATRIX = {1: "ITU709", 4: "FCC", 5: "ITU601", 6: "ITU601", 7: "SMPTE240M", 9: "BT2020", 10: "BT2020"}
#: Untagged video at least this tall is taken as HD (BT.709 matrix), else SD (BT.601).
_HD_MIN_HEIGHT_PX = 720
_AVCOL_RANGE_MPEG = 1
_AVCOL_RANGE_JPEG = 2
#: Encoders whose YUV is full range (JPEG's): FFmpeg's mjpeg refuses limited-range YUV unless
#: told to be non-standard, and players read its frames as full range.
_FULL_RANGE_CODECS = frozenset({"mjpeg"})
#: DNxHD's fixed profiles take only a few (frame size, bitrate, pixel format) triples; its
#: resolution-independent DNxHR profiles take any frame size from 256x120. The profile for
#: each pixel format FFmpeg's dnxhd encoder takes: HQ (8-bit 4:2:2), HQX (10-bit 4:2:2),
#: 4:4:4 (10-bit).
_DNXHR_PROFILES = {
    "yuv422p": "dnxhr_hq",
    "yuv422p10le": "dnxhr_hqx",
    "yuv444p10le": "dnxhr_444",
    "gbrp10le": "dnxhr_444",
}
_AVCOL_TRC = {"rec709": 1, "linear": 8, "srgb": 13}

#: Containers whose header frame count is the number of coded frames (the MP4/MOV
#: sample table). Elsewhere it is absent (Matroska, WebM) or counts time slots (AVI),
#: so frames are counted from the demuxed packets instead.
_EXACT_FRAME_COUNT_FORMATS = frozenset({"mov", "mp4", "m4a", "3gp", "3g2", "mj2"})

#: Jumping ahead by more than this many seconds seeks instead of decoding through.
_SEEK_AHEAD_S = 2.0

_FFMPEG_ERRORS = (av.FFmpegError, OSError, ValueError, UnicodeDecodeError)

#: (extension, FFmpeg muxer) of the containers suggested when a codec does not fit the output's.
_CONTAINERS = ((".mp4", "mp4"), (".mov", "mov"), (".mkv", "matroska"), (".webm", "webm"), (".avi", "avi"))
#: Encoders suggested for a container (those it takes and this FFmpeg has).
_USUAL_ENCODERS = (
    "libx264",
    "libx265",
    "prores_ks",
    "ffv1",
    "dnxhd",
    "png",
    "mpeg4",
    "libvpx-vp9",
    "libaom-av1",
)


def _codecs_of(muxer: str) -> frozenset[str]:
    """Codecs the FFmpeg muxer ``muxer`` can hold (nothing is written: an in-memory container)."""
    import io

    try:
        container = av.open(io.BytesIO(), "w", format=muxer)
    except _FFMPEG_ERRORS:
        return frozenset()
    try:
        return frozenset(container.supported_codecs)
    finally:
        with contextlib.suppress(*_FFMPEG_ERRORS):
            container.close()


def _reason(exc: BaseException) -> str:
    """FFmpeg's own words for an error, without the errno and the repeated file name."""
    strerror = getattr(exc, "strerror", None)
    if strerror:
        return one_line(strerror)
    filename = getattr(exc, "filename", None)
    return library_reason(exc, filename) if filename else one_line(exc)


def _subsampled(pix_fmt: str, width: int, height: int) -> bool:
    fmt = av.VideoFormat(pix_fmt, width, height)
    return any(c.width != width or c.height != height for c in fmt.components)


def _bits(pix_fmt: str) -> int:
    return max(c.bits for c in av.VideoFormat(pix_fmt).components)


def _is_rgb(pix_fmt: str) -> bool:
    return pix_fmt.startswith(("gbr", "rgb", "bgr", "argb", "abgr", "0rgb", "0bgr"))


def _matrix_of(frame) -> str:
    """YUV matrix of a decoded frame: its tag, else BT.709 for HD and BT.601 for SD.

    Untagged video is common; the HD/SD rule is what players (mpv, browsers) assume,
    whereas FFmpeg's own default would decode untagged HD with the BT.601 matrix.
    """
    tagged = int(frame.colorspace or 0)
    if tagged in _SWS_MATRIX:
        return _SWS_MATRIX[tagged]
    return "ITU709" if frame.height >= _HD_MIN_HEIGHT_PX else "ITU601"


def choose_pix_fmt(codec: str, width: int, height: int, pix_fmt: str | None = None) -> str:
    """The pixel format to encode with.

    Default: ``yuv420p`` when both sizes are even (the most compatible), else ``yuv444p``
    (chroma at full resolution represents any size); for encoders offering neither,
    the first format they list that fits the size (any, when both sizes are even: dnxhd's
    ``yuv422p``).

    Raises
    ------
    SettingsError
        ``pix_fmt`` is unknown, not supported by the encoder, or subsampled with an odd size.
    """
    try:
        formats = [f.name for f in (av.codec.Codec(codec, "w").video_formats or [])]
    except _FFMPEG_ERRORS:
        raise SettingsError(f"unknown video encoder {codec!r}") from None
    odd = width % 2 or height % 2
    if pix_fmt is not None:
        try:
            av.VideoFormat(pix_fmt)
        except _FFMPEG_ERRORS:
            raise SettingsError(f"unknown pixel format {pix_fmt!r}") from None
        if formats and pix_fmt not in formats:
            raise SettingsError(
                f"encoder {codec} does not take pixel format {pix_fmt}; it takes {', '.join(formats)}"
            )
        if _subsampled(pix_fmt, width, height):
            raise SettingsError(
                f"pixel format {pix_fmt} needs an even frame size, got {width}x{height}; "
                "use yuv444p (or leave the pixel format unset)"
            )
        return pix_fmt
    preferred = ["yuv444p", "yuv444p10le", "gbrp", "bgr0", "rgb24"] if odd else ["yuv420p"]
    for name in preferred:
        if not formats or name in formats:
            return name
    for name in formats:  # the encoder's own order; a subsampled format needs even sizes
        if (not odd or not _subsampled(name, width, height)) and not av.VideoFormat(name).has_palette:
            return name
    raise SettingsError(
        f"encoder {codec} cannot encode a {width}x{height} frame (its pixel formats "
        f"{', '.join(formats)} all need even sizes); choose another codec or frame size"
    )


def _open_input(path: str, what: str = "video"):
    check_input_file(path, what)
    try:
        return av.open(path, "r")
    except _FFMPEG_ERRORS as exc:
        raise InputError(
            path, f"cannot read {what} ({_reason(exc)}): not a video FFmpeg reads, or corrupt"
        ) from None


class VideoSource(FrameSource):
    """Frames of a video file, decoded with PyAV; use :func:`compositor.io.open_source`.

    The first frame is decoded on open, so an unreadable or corrupt video fails early
    with an :class:`InputError`.

    Notes
    -----
    ``n_frames`` comes from the MP4/MOV sample table; for other containers, whose
    headers lack it (Matroska, WebM) or count time slots rather than frames (AVI), it
    is the number of video packets, counted on open by demuxing without decoding.
    Rotation metadata and non-square pixels are ignored (frames are returned as stored).
    """

    def __init__(self, path: str | os.PathLike, *, transfer: str | None = None):
        self.path = os.fspath(path)
        self.transfer = check_transfer(transfer or "srgb")
        self.frame_numbers = None
        self._container = _open_input(self.path)
        try:
            self._init_stream()
        except BaseException:
            self.close()
            raise

    def _init_stream(self) -> None:
        c = self._container
        if not c.streams.video:
            raise InputError(self.path, "has no video stream")
        stream = c.streams.video[0]
        stream.thread_type = "AUTO"
        self._stream = stream
        self.has_audio = bool(c.streams.audio)
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        if not rate or rate <= 0:
            raise InputError(self.path, "the video has no frame rate")
        self.fps_fraction = Fraction(rate)
        n = int(stream.frames or 0)
        format_names = set((c.format.name or "").split(","))
        if n <= 0 or not format_names & _EXACT_FRAME_COUNT_FORMATS:
            n = self._count_packets()
        if n <= 0:
            raise InputError(self.path, "the video has zero frames")
        self.n_frames = n
        self._decoder: Iterator | None = None
        self._next_index = 0
        first = self._decode_next(0)
        if first is None:
            raise InputError(self.path, "the video has zero decodable frames (corrupt?)")
        self.width, self.height = int(first.width), int(first.height)
        time_base = first.time_base or stream.time_base
        self._time_base = Fraction(time_base) if time_base else None
        self._start_s = (
            float(first.pts * self._time_base) if (first.pts is not None and self._time_base) else 0.0
        )
        self._pending = (0, first)
        self._next_index = 1

    def _count_packets(self) -> int:
        try:
            count = sum(1 for p in self._container.demux(self._stream) if p.size > 0)
            self._container.seek(0, stream=self._stream, backward=True)
        except _FFMPEG_ERRORS as exc:
            raise InputError(self.path, f"cannot read video: {_reason(exc)}") from None
        self._decoder = None
        return count

    def _decode_next(self, index: int):
        """The next decoded frame, or None at the end of the stream."""
        if self._decoder is None:
            self._decoder = self._container.decode(self._stream)
        try:
            return next(self._decoder)
        except StopIteration:
            return None
        except _FFMPEG_ERRORS as exc:
            raise InputError(self.path, f"corrupt video data near frame {index}: {_reason(exc)}") from None

    def _index_of(self, frame) -> int | None:
        if frame.pts is None or not self._time_base:
            return None
        t = float(frame.pts * self._time_base) - self._start_s
        return int(round(t * float(self.fps_fraction)))

    def _seek(self, index: int) -> None:
        stream = self._stream
        target_s = self._start_s + index / float(self.fps_fraction)
        ts = int(math.floor(target_s / float(stream.time_base))) if stream.time_base else 0
        try:
            self._container.seek(ts, stream=stream, backward=True, any_frame=False)
        except _FFMPEG_ERRORS as exc:
            raise InputError(self.path, f"cannot seek to frame {index}: {_reason(exc)}") from None
        self._decoder = None
        self._pending = None
        self._next_index = None  # known again from the first decoded frame's timestamp

    def _frame_at(self, index: int):
        if self._pending is not None and self._pending[0] == index:
            frame = self._pending[1]
            self._pending = None
            self._next_index = index + 1
            return frame
        self._pending = None
        ahead_limit = max(1, int(_SEEK_AHEAD_S * float(self.fps_fraction)))
        nxt = self._next_index
        if nxt is None or index < nxt or index - nxt > ahead_limit:
            self._seek(index)
        decoded_until = self._next_index
        while True:
            frame = self._decode_next(index)
            if frame is None:
                raise InputError(
                    self.path,
                    f"frame {index} could not be decoded: the video ends after "
                    f"{decoded_until if decoded_until is not None else 'fewer'} frames "
                    f"(its header says {self.n_frames}; the file may be truncated)",
                )
            if self._next_index is None:
                got = self._index_of(frame)
                if got is None:  # no timestamps: restart from the beginning and count
                    self._seek_to_start()
                    continue
                if got > index:  # landed past the target: start over from the top
                    self._seek_to_start()
                    continue
            else:
                got = self._next_index
            self._next_index = got + 1
            decoded_until = self._next_index
            if got == index:
                return frame

    def _seek_to_start(self) -> None:
        try:
            self._container.seek(0, stream=self._stream, backward=True)
        except _FFMPEG_ERRORS as exc:
            raise InputError(self.path, f"cannot seek: {_reason(exc)}") from None
        self._decoder = None
        self._pending = None
        self._next_index = 0

    has_codes = True

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as (H, W, 3) float32 scene-linear."""
        return decode_integers(self.read_codes(index), self.transfer)

    def read_codes(self, index: int) -> np.ndarray:
        """Frame ``index`` as (H, W, 3) uint8 (uint16 for > 8-bit video) RGB code values."""
        i = self._check_index(index)
        if self._container is None:
            raise RuntimeError(f"{self.path}: the video source is closed")
        return self._codes(self._frame_at(i))

    def _codes(self, frame) -> np.ndarray:
        deep = _bits(frame.format.name) > 8
        kwargs = {"format": "rgb48le" if deep else "rgb24"}
        if not _is_rgb(frame.format.name):
            kwargs["src_colorspace"] = _matrix_of(frame)
            if frame.color_range:
                kwargs["src_color_range"] = frame.color_range
        try:
            codes = frame.to_ndarray(**kwargs)
        except _FFMPEG_ERRORS as exc:
            raise InputError(self.path, f"cannot convert a frame to RGB: {_reason(exc)}") from None
        return codes

    def close(self) -> None:
        """Close the file; idempotent."""
        container = getattr(self, "_container", None)
        if container is not None:
            with contextlib.suppress(*_FFMPEG_ERRORS):
                container.close()
            self._container = None
            self._decoder = None
            self._pending = None


def audio_span_s(
    frame_indices: Sequence[int], n_frames: int, fps: float, start_s: float = 0.0, what: str = "--frames"
) -> tuple[float, float] | tuple[()] | None:
    """The part of a clip's audio that goes with the rendered frames (issue 13).

    Parameters
    ----------
    frame_indices : sequence of int
        Indices (0-based) in the clip of the frames written to the video, in order.
    n_frames : int
        The clip's frame count.
    fps : float
        The clip's frame rate [frames/s].
    start_s : float
        Time of the clip's frame 0 on its own clock [s].
    what : str
        The flag or spec named in the warning.

    Returns
    -------
    None
        Every frame of the clip, in order: the audio is kept as it is.
    (start, end)
        A contiguous run of frames ``a..b``: the audio of ``[a / fps, (b + 1) / fps)``
        (plus ``start_s``), moved to 0, so a sound at frame k plays at the k-th frame of the
        video (``compositor.io.VideoSink``, exact to one audio packet).
    ()
        Frames with gaps or steps (``1-10,20-30``, ``1-100x2``): the video is a montage whose
        frames do not follow the clip's time, and no cut of the audio fits it, so the video
        is written without audio (and a RainifyWarning says so).
    """
    idx = [int(i) for i in frame_indices]
    if not idx:
        return None
    if idx == list(range(n_frames)):
        return None
    if idx != list(range(idx[0], idx[0] + len(idx))):
        warnings.warn(
            RainifyWarning(
                f"{what} has gaps or steps: the video is written without audio "
                "(the audio is kept only for a contiguous range of frames)"
            ),
            stacklevel=3,
        )
        return ()
    return (start_s + idx[0] / fps, start_s + (idx[-1] + 1) / fps)


class _AudioCopier:
    """Carries the audio streams of one video into an output container, interleaved.

    Packets are remuxed unchanged where the output container accepts the codec;
    otherwise (e.g. PCM into WebM) they are decoded and re-encoded with the container's
    default audio codec. ``mux_until(t)`` writes every packet earlier than ``t``
    seconds, so audio and video interleave as the video is encoded and nothing is
    buffered beyond one packet.
    """

    def __init__(self, source_path: str, output, span_s: tuple[float, float] | None = None):
        self.path = source_path
        if span_s is not None:
            start, end = (float(v) for v in span_s)
            if not (math.isfinite(start) and start >= 0 and end > start):
                raise SettingsError(f"the audio span must be 0 <= start < end, got {span_s}")
            self._span = (start, end)
        else:
            self._span = None
        self._src = _open_input(source_path, "video")
        self._out = output
        self._map = {}
        for s in self._src.streams.audio:
            try:
                out_stream = output.add_stream_from_template(s)
                self._map[s.index] = (out_stream, None)
            except _FFMPEG_ERRORS:
                codec = output.default_audio_codec
                if not codec or codec == "none":
                    raise SettingsError(
                        f"{output.name}: this container cannot hold audio; "
                        "choose another output format or drop the audio"
                    ) from None
                layout = s.codec_context.layout.name if s.codec_context.layout else "stereo"
                out_stream = output.add_stream(codec, rate=s.codec_context.sample_rate, layout=layout)
                self._map[s.index] = (out_stream, s)
        self._packets = self._src.demux(*self._src.streams.audio) if self._map else iter(())
        self._peek = None
        self._done = not self._map

    def _next(self):
        if self._peek is None and not self._done:
            try:
                self._peek = next(self._packets)
            except StopIteration:
                self._done = True
            except _FFMPEG_ERRORS as exc:
                raise InputError(self.path, f"cannot read its audio: {_reason(exc)}") from None
        return self._peek

    def mux_until(self, t_s: float | None) -> None:
        """Write the audio packets that start before output time ``t_s`` (None: all).

        With a span ``(start, end)``, only source packets starting in ``[start, end)``
        are written, moved earlier by ``start``.
        """
        start, end = self._span if self._span is not None else (-math.inf, math.inf)
        while True:
            packet = self._next()
            if packet is None:
                break
            timed = packet.pts is not None and packet.time_base is not None
            src_t = float(packet.pts * packet.time_base) if timed else None
            if src_t is not None and src_t >= end:
                self._done, self._peek = True, None  # past the span: nothing more to copy
                break
            offset = start if self._span is not None else 0.0
            if t_s is not None and src_t is not None and src_t - offset >= t_s:
                break
            self._peek = None
            if src_t is not None and src_t < start - 1e-9:
                continue
            out_stream, transcode_from = self._map[packet.stream.index]
            if transcode_from is None:
                if packet.dts is None or packet.size == 0:
                    continue  # demuxer's end-of-stream marker
                if self._span is not None and start > 0:
                    shift = int(round(start / float(packet.time_base)))
                    packet.pts -= shift
                    packet.dts -= shift
                packet.stream = out_stream
                self._out.mux(packet)
            else:
                try:
                    frames = packet.decode()
                except _FFMPEG_ERRORS as exc:
                    raise InputError(self.path, f"cannot decode its audio: {_reason(exc)}") from None
                for frame in frames:
                    frame.pts = None
                    self._out.mux(out_stream.encode(frame))
        if t_s is None:
            for out_stream, transcode_from in self._map.values():
                if transcode_from is not None:
                    self._out.mux(out_stream.encode(None))

    def close(self) -> None:
        with contextlib.suppress(*_FFMPEG_ERRORS):
            self._src.close()


class VideoSink(FrameSink):
    """Encodes frames into a video file; use :func:`compositor.io.open_sink`.

    ``frame_number`` is not stored in the video: frames are placed one after another
    at the exact frame rate in the order they are written. RGBA frames are written
    as their (premultiplied) colour, i.e. over black.

    Audio from ``audio_from`` is copied whole at its own timing by default (a render
    of the full clip keeps the audio as it was); ``audio_span_s = (start, end)`` copies
    only the packets starting in that span of the source, moved to start at 0 — for a
    render of frames ``a..b`` pass ``(a / fps, (b + 1) / fps)``. Packets are whole
    (about 21 ms for AAC), so the cut is exact to one packet.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        width: int,
        height: int,
        fps: Fraction,
        codec: str = "libx264",
        crf: int | None = 18,
        pix_fmt: str | None = None,
        audio_from: str | os.PathLike | None = None,
        audio_span_s: tuple[float, float] | None = None,
        transfer: str = "srgb",
        colour_tags: tuple[int, int] | None = None,
    ):
        self.path = os.fspath(path)
        #: (color_trc, color_primaries) FFmpeg tags; None: those of ``transfer`` and BT.709
        #: (frames converted by an OCIO processor first are written with ``transfer`` linear
        #: and their colour space's tags, ``io._colour.video_colour_tags``)
        self._colour_tags = colour_tags
        self.width, self.height = int(width), int(height)
        self.fps_fraction = Fraction(fps)
        self.transfer = check_transfer(transfer)
        self.codec = codec
        if codec not in av.codecs_available:
            raise SettingsError(f"unknown video encoder {codec!r} (not in this FFmpeg build)")
        self.pix_fmt = choose_pix_fmt(codec, self.width, self.height, pix_fmt)
        if crf is not None and (not isinstance(crf, int | np.integer) or not 0 <= crf <= 63):
            raise SettingsError(f"--crf must be an integer 0..63, got {crf!r}")
        self.written: list[str] = []
        self._n = 0
        self._closed = False
        self._audio = None
        self._container = None
        self._created = prepare_output_folder(self.path)
        remove_stale_temps(self.path)
        self._tmp = temp_path_for(self.path)
        try:
            self._container = av.open(self._tmp, "w")
        except _FFMPEG_ERRORS as exc:
            remove_quietly(self._tmp)
            remove_empty_folders(self._created)
            raise SettingsError(
                f"{self.path}: FFmpeg cannot write this kind of file ({_reason(exc)}); "
                "use .mp4, .mov or .mkv, or a sequence pattern such as out.####.exr"
            ) from None
        try:
            self._check_codec_fits()
            self._setup_video(crf)
            if audio_from is not None:
                self._audio = _AudioCopier(os.fspath(audio_from), self._container, audio_span_s)
        except BaseException:
            self.abort()
            raise

    def _check_codec_fits(self) -> None:
        """Refuse, before any frame, a codec the container cannot hold (``prores_ks`` in .mp4,
        ``ffv1`` in .mov, ``png`` in .mkv), naming what would work (FFmpeg's
        ``avformat_query_codec``, through PyAV's ``supported_codecs``)."""
        supported = self._container.supported_codecs
        if self.codec in supported:
            return
        ext = os.path.splitext(self.path)[1].lower() or self._container.format.name
        homes = [e for e, fmt in _CONTAINERS if self.codec in _codecs_of(fmt)]
        usual = [c for c in _USUAL_ENCODERS if c in supported and c in av.codecs_available]
        either = ", ".join(homes[:-1]) + f" or {homes[-1]}" if len(homes) > 1 else "".join(homes)
        where = f"use {either} for {self.codec}" if homes else f"no usual container takes {self.codec}"
        raise SettingsError(
            f"--codec {self.codec}: a {ext} file cannot hold it; {where}, "
            f"or for {ext} one of {', '.join(usual) or 'the default libx264'}"
        )

    def _setup_video(self, crf: int | None) -> None:
        stream = self._container.add_stream(self.codec, rate=self.fps_fraction)
        stream.width, stream.height = self.width, self.height
        stream.pix_fmt = self.pix_fmt
        options = {}
        if crf is not None and self.codec in CRF_CODECS:
            options["crf"] = str(int(crf))
        if self.codec in ("libx264", "libx264rgb"):
            options["rc-lookahead"] = str(X264_RC_LOOKAHEAD)
        if self.codec == "dnxhd" and self.pix_fmt in _DNXHR_PROFILES:
            options["profile"] = _DNXHR_PROFILES[self.pix_fmt]
        stream.options = options
        cc = stream.codec_context
        cc.time_base = Fraction(1) / self.fps_fraction
        self._rgb_target = _is_rgb(self.pix_fmt)
        self._full_range = self.codec in _FULL_RANGE_CODECS
        if not self._rgb_target:
            cc.colorspace = _AVCOL_SPC_BT709
            cc.color_range = _AVCOL_RANGE_JPEG if self._full_range else _AVCOL_RANGE_MPEG
        cc.color_primaries = _AVCOL_PRI_BT709
        cc.color_trc = _AVCOL_TRC[self.transfer]
        if self._colour_tags is not None:
            cc.color_trc, cc.color_primaries = (int(t) for t in self._colour_tags)
        self._deep = _bits(self.pix_fmt) > 8
        self._stream = stream
        self._open_encoder(cc)

    def _open_encoder(self, cc) -> None:
        """Open the encoder now, so that settings it refuses (a frame size DNxHR does not
        take, say) are one clear error before any frame is rendered, in FFmpeg's words."""
        level = av.logging.get_level()
        av.logging.set_level(av.logging.ERROR)
        try:
            with av.logging.Capture() as logs:
                cc.open()
        except _FFMPEG_ERRORS as exc:
            said = [one_line(text) for lvl, _name, text in logs if lvl <= av.logging.ERROR and text.strip()]
            reason = said[0] if said else _reason(exc)
            raise SettingsError(
                f"--codec {self.codec}: FFmpeg cannot encode a {self.width}x{self.height} {self.pix_fmt} "
                f"video with it ({reason}); choose another codec or frame size"
            ) from None
        finally:
            av.logging.set_level(level)

    def _mux(self, packets) -> None:
        self._container.mux(packets)

    def write(self, frame_linear: np.ndarray, frame_number: int | None = None) -> None:
        """Encode the next frame ((H, W, 3|4) float32 scene-linear)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: sink is closed")
        rgb = self._check_frame(frame_linear)[:, :, :3]
        self.write_codes(encode_integers(rgb, self.transfer, self.code_dtype))

    @property
    def code_dtype(self):
        """The dtype of :meth:`write_codes`' frames: uint16 for > 8-bit formats, else uint8."""
        return np.dtype(np.uint16 if self._deep else np.uint8)

    def write_codes(self, codes: np.ndarray, frame_number: int | None = None) -> None:
        """Encode the next frame given as (H, W, 3) code values of :attr:`code_dtype`
        (``transfer``-encoded RGB, as :meth:`write` makes them from linear light)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: sink is closed")
        codes = np.asarray(codes)
        if codes.shape != (self.height, self.width, 3) or codes.dtype != self.code_dtype:
            raise SettingsError(
                f"{self.path}: frames must be ({self.height}, {self.width}, 3) {self.code_dtype}, "
                f"got {codes.shape} {codes.dtype}"
            )
        frame = av.VideoFrame.from_ndarray(
            np.ascontiguousarray(codes), format="rgb48le" if self._deep else "rgb24"
        )
        if self._rgb_target:
            frame = frame.reformat(format=self.pix_fmt)
        else:
            frame = frame.reformat(
                format=self.pix_fmt,
                dst_colorspace="ITU709",
                dst_color_range="JPEG" if self._full_range else "MPEG",
            )
        frame.pts = self._n
        frame.time_base = Fraction(1) / self.fps_fraction
        self._guard(lambda: self._encode(frame))
        self._n += 1

    def _encode(self, frame) -> None:
        self._mux(self._stream.encode(frame))
        if self._audio is not None:
            self._audio.mux_until(self._n / float(self.fps_fraction))

    def _guard(self, fn) -> None:
        try:
            fn()
        except (av.FFmpegError, OSError) as exc:
            self.abort()
            reason = getattr(exc, "strerror", None) or one_line(exc)
            raise InputError(self.path, f"cannot write video ({reason})") from None

    @property
    def frames_written(self) -> int:
        """Frames encoded so far."""
        return self._n

    def close(self) -> None:
        """Flush the encoder, finish the file and move it into place; idempotent."""
        if self._closed:
            return
        if self._n == 0:
            self.abort()
            raise SettingsError(f"{self.path}: no frames were written; no video was made")

        def finish():
            self._mux(self._stream.encode(None))
            if self._audio is not None:
                self._audio.mux_until(None)
            self._container.close()
            commit(self._tmp, self.path)

        self._guard(finish)
        if self._audio is not None:
            self._audio.close()
        self._closed = True
        self.written.append(self.path)

    def abort(self) -> None:
        """Stop and delete the half-written video; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._container is not None:
            with contextlib.suppress(*_FFMPEG_ERRORS):
                self._container.close()
        if self._audio is not None:
            self._audio.close()
        remove_quietly(self._tmp)
        remove_empty_folders(self._created)
