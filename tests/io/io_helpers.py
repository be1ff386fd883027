"""Tiny media made on the fly for the io tests (a few kB each, built with PyAV / OIIO)."""

from __future__ import annotations

from fractions import Fraction

import av
import numpy as np
import OpenImageIO as oiio


def frame_codes(index: int, width: int, height: int) -> np.ndarray:
    """An 8-bit RGB test frame that identifies its index (0..80): flat levels
    20 + 25 * (index % 9) in R and 20 + 25 * (index // 9) in B, a horizontal ramp in G."""
    if not 0 <= index < 81:
        raise ValueError("test frames identify indices 0..80")
    img = np.empty((height, width, 3), np.uint8)
    img[..., 0] = 20 + 25 * (index % 9)
    img[..., 1] = np.linspace(16, 235, width, dtype=np.float64).round().astype(np.uint8)[None, :]
    img[..., 2] = 20 + 25 * (index // 9)
    return img


def index_of_frame(frame_linear: np.ndarray) -> int:
    """Inverse of :func:`frame_codes` on a decoded (linear) frame."""
    from compositor.io import linear_to_srgb

    red = float(linear_to_srgb(frame_linear[..., 0]).mean() * 255)
    blue = float(linear_to_srgb(frame_linear[..., 2]).mean() * 255)
    return int(round((red - 20) / 25)) + 9 * int(round((blue - 20) / 25))


def make_clip(
    path,
    *,
    width: int = 32,
    height: int = 18,
    n_frames: int = 8,
    fps: Fraction = Fraction(24),
    audio: str | None = "aac",
    pix_fmt: str | None = None,
    gop: int | None = None,
    crf: int = 0,
    sample_rate: int = 48000,
) -> None:
    """Write a test clip: H.264 (lossless crf 0 by default) + an optional audio stream."""
    out = av.open(str(path), "w")
    vs = out.add_stream("libx264", rate=fps)
    vs.width, vs.height = width, height
    vs.pix_fmt = pix_fmt or ("yuv444p" if width % 2 or height % 2 else "yuv420p")
    vs.options = {"crf": str(crf), **({"g": str(gop), "keyint_min": str(gop)} if gop else {})}
    cc = vs.codec_context  # tagged as rainify's sink tags its output
    cc.colorspace, cc.color_range, cc.color_primaries, cc.color_trc = 1, 1, 1, 13
    a_stream = None
    if audio is not None:
        a_stream = out.add_stream(audio, rate=sample_rate, layout="mono")
    for i in range(n_frames):
        f = av.VideoFrame.from_ndarray(frame_codes(i, width, height), format="rgb24")
        f = f.reformat(format=vs.pix_fmt, dst_colorspace="ITU709", dst_color_range="MPEG")
        f.pts = i
        out.mux(vs.encode(f))
    out.mux(vs.encode(None))
    if a_stream is not None:
        n = int(sample_rate * n_frames / fps)
        t = np.arange(n) / sample_rate
        samples = (0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)
        fmt = "fltp"
        if audio.startswith("pcm_s16"):
            samples, fmt = (samples * 32767).astype(np.int16), "s16"
        elif audio == "pcm_mulaw":
            samples, fmt = (samples * 32767).astype(np.int16), "s16"
        block = 1024
        for s in range(0, n, block):
            chunk = np.ascontiguousarray(samples[None, s : s + block])
            af = av.AudioFrame.from_ndarray(chunk, format=fmt, layout="mono")
            af.sample_rate = sample_rate
            af.pts = s
            out.mux(a_stream.encode(af))
        out.mux(a_stream.encode(None))
    out.close()


def write_raw(path, array: np.ndarray, channels=None, pixel_type: str | None = None) -> None:
    """Write an image with OpenImageIO directly (independent of the code under test)."""
    a = np.asarray(array)
    if a.ndim == 2:
        a = a[:, :, None]
    h, w, c = a.shape
    ptype = pixel_type or {
        np.dtype(np.uint8): "uint8",
        np.dtype(np.uint16): "uint16",
        np.dtype(np.float16): "half",
    }.get(a.dtype, "float")
    spec = oiio.ImageSpec(w, h, c, ptype)
    if channels is not None:
        spec.channelnames = tuple(channels)
    spec.attribute("oiio:UnassociatedAlpha", 1)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(np.ascontiguousarray(a)), out.geterror()
    out.close()


def read_raw(path) -> tuple[np.ndarray, tuple[str, ...], str]:
    """Read an image with OpenImageIO directly: (pixels as stored, channel names, type)."""
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    pixels = inp.read_image(str(spec.format))
    inp.close()
    return np.asarray(pixels), tuple(spec.channelnames), str(spec.format)


def assert_one_line_naming(exc_info, path) -> None:
    """The error is one line and names the file (as the CLI will print it)."""
    message = str(exc_info.value)
    assert "\n" not in message, message
    assert str(path) in message, message
