"""I/O timings and streaming memory at 1080p (a benchmark, not a test: nothing is asserted).

Run from the repository root::

    .venv/bin/python tests/io/io_bench.py            # per-frame timings
    .venv/bin/python tests/io/io_bench.py --rss 24   # peak RSS of a 24-frame transcode
    .venv/bin/python tests/io/io_bench.py --rss 96   # ... and of 96 frames: about the same

Every number is the median over a few frames after one warm-up frame.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from compositor.io import open_sink, open_source  # noqa: E402

W, H = 1920, 1080


def _frame(i: int) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    f = np.empty((H, W, 3), np.float32)
    f[..., 0] = x / W
    f[..., 1] = y / H
    f[..., 2] = 0.5 + 0.4 * np.sin(0.05 * (x + 7 * i))
    return f


def _median_time(fn, n: int) -> float:
    fn(0)
    times = []
    for i in range(1, n + 1):
        t = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def timings(n: int = 6) -> None:
    frames = [_frame(i) for i in range(n + 1)]
    with tempfile.TemporaryDirectory() as d:
        video = os.path.join(d, "bench.mp4")
        sink = open_sink(video, width=W, height=H, fps=24)
        t_enc = _median_time(lambda i: sink.write(frames[i], i), n)
        t0 = time.perf_counter()
        sink.close()
        t_flush = time.perf_counter() - t0
        src = open_source(video)
        t_dec = _median_time(lambda i: src.read(i), n)
        src.close()
        results = {
            "video encode (libx264 crf 18, per frame)": t_enc,
            f"video encoder flush at close ({n + 1} frames)": t_flush,
            "video decode to linear float32": t_dec,
        }
        for ext, dtype in [("exr", "half"), ("exr", "float"), ("png", "uint8"), ("png", "uint16")]:
            pattern = os.path.join(d, f"seq_{dtype}.####.{ext}")
            sink = open_sink(pattern, width=W, height=H, fps=24, image_dtype=dtype)
            t_w = _median_time(lambda i, s=sink: s.write(frames[i], i + 1), n)
            sink.close()
            src = open_source(pattern)
            t_r = _median_time(lambda i, s=src: s.read(i), n)
            results[f"{ext} {dtype} write"] = t_w
            results[f"{ext} {dtype} read"] = t_r
    for name, t in results.items():
        print(f"{name:48s} {1000 * t:8.1f} ms")


def _vm(field: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def rss(n_frames: int) -> None:
    """Transcode an n-frame 1080p video through the interface, printing the resident
    memory every 24 frames: it levels off once x264's look-ahead (40 frames at the
    default preset) is full, instead of growing with the length."""
    with tempfile.TemporaryDirectory() as d:
        src_path = os.path.join(d, "in.mp4")
        base = _frame(0)
        with open_sink(src_path, width=W, height=H, fps=24) as sink:
            for i in range(n_frames):
                sink.write(np.roll(base, 8 * i, axis=1), i)
        print(f"after writing the {n_frames}-frame input: RSS {_vm('VmRSS'):.0f} MB")
        with (
            open_source(src_path) as src,
            open_sink(os.path.join(d, "out.mp4"), width=W, height=H, fps=24) as sink,
        ):
            for i, frame in src.iter_frames():
                sink.write(frame, i)
                if (i + 1) % 24 == 0:
                    print(f"transcoded {i + 1:4d} frames: RSS {_vm('VmRSS'):.0f} MB")
    print(f"{n_frames} frames 1080p: peak RSS {_vm('VmHWM'):.0f} MB")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rss", type=int, metavar="N", help="peak RSS of an N-frame transcode")
    args = parser.parse_args()
    if args.rss:
        rss(args.rss)
    else:
        timings()
