"""Timings of the render passes alone: ``python -m compositor.gl.bench [--width W ...]``.

Synthetic inputs (uniformly scattered falling drops and ballistic droplets, a flat scene
depth) at a chosen resolution; each pass is timed ``--repeat`` times after a warm-up call
and the best and median wall times are printed, with the GL renderer's name. Wall time
includes packing the instance data, the draw, and reading the result back.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from ..scene.camera import Intrinsics
from .batches import DropletBatch, StreakBatch
from .context import gl_renderer_name
from .renderer import Renderer


def synthetic_streaks(rng: np.random.Generator, n: int, exposure_s: float = 1 / 120) -> StreakBatch:
    """``n`` drops uniform in the frustum volume (0.25..40 m), D 0.5..3 mm falling 4..9 m/s."""
    near, far = 0.25, 40.0
    z = (near**3 + (far**3 - near**3) * rng.random(n)) ** (1.0 / 3.0)  # density ~ z^2
    xy = rng.uniform(-0.6, 0.6, (n, 2)) * z[:, None]
    start = np.c_[xy, z]
    speed = rng.uniform(4.0, 9.0, n)
    end = start + np.c_[np.zeros(n), speed * exposure_s, np.zeros(n)]
    radius = rng.uniform(0.25e-3, 1.5e-3, n)
    return StreakBatch(
        start.astype(np.float32),
        end.astype(np.float32),
        radius.astype(np.float32),
        rng.integers(0, 8, n).astype(np.int32),
        np.ones(n, np.float32),
    )


def synthetic_droplets(rng: np.random.Generator, n: int, n_sub: int) -> DropletBatch:
    """``n`` splash droplets 1..10 m away, 1.5 m/s, radius 0.05..0.5 mm, S sub-frames."""
    p0 = np.c_[rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(1.0, 10.0, n)]
    p0[:, :2] *= p0[:, 2:3]
    v0 = rng.normal(0.0, 1.5, (n, 3))
    t = (np.arange(n_sub) + 0.5) / n_sub / 60.0
    pos = p0[None] + t[:, None, None] * v0[None] + 0.5 * t[:, None, None] ** 2 * [0, 9.81, 0]
    return DropletBatch(
        pos.astype(np.float32), rng.uniform(5e-5, 5e-4, n).astype(np.float32), np.ones(n, np.float32)
    )


def _time(fn, repeat: int) -> tuple[float, float]:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=1920)
    parser.add_argument("--height", type=int, default=1080)
    parser.add_argument("--drops", type=int, default=100_000, help="streaks per frame")
    parser.add_argument("--droplets", type=int, default=20_000, help="splash droplets per frame")
    parser.add_argument("--subframes", type=int, default=8)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    camera = Intrinsics.from_fov(args.width, args.height, 60.0)
    renderer = Renderer(camera)
    h, w = args.height, args.width
    renderer.set_scene_depth(np.full((h, w), 20.0, np.float32))
    renderer.set_streak_textures(rng.uniform(0.2, 1.0, (8, 32, 8, 3)).astype(np.float32))
    yy, xx = (np.mgrid[0:32, 0:32] + 0.5) / 16.0 - 1.0
    sprite = np.zeros((32, 32, 4), np.float32)
    sprite[..., :3] = 0.8
    sprite[..., 3] = xx**2 + yy**2 <= 1.0
    renderer.set_droplet_sprite(sprite)
    streaks = synthetic_streaks(rng, args.drops)
    droplets = synthetic_droplets(rng, args.droplets, args.subframes)
    k = 2000
    tri = np.c_[rng.uniform(-2, 2, (k, 2)), rng.uniform(2, 10, k)]
    vertices = (tri[:, None, :] + rng.normal(0, 0.02, (k, 3, 3))).astype(np.float32)
    layer = np.empty((h, w, 4), np.float32)
    bg = rng.uniform(0, 1, (h, w, 3)).astype(np.float32)
    bg8 = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    out3 = np.empty((h, w, 3), np.float32)
    out8 = np.empty((h, w, 3), np.uint8)
    print(f"renderer: {gl_renderer_name()}; {w}x{h}")
    cases = [
        (f"render_streaks ({args.drops} drops)", lambda: renderer.render_streaks(streaks, out=layer)),
        (
            f"render_droplets subframes ({args.droplets} x {args.subframes})",
            lambda: renderer.render_droplets(droplets, "subframes", out=layer),
        ),
        (
            f"render_droplets analytic ({args.droplets} x {args.subframes})",
            lambda: renderer.render_droplets(droplets, "analytic", out=layer),
        ),
        (
            f"render_triangles ({k})",
            lambda: renderer.render_triangles(vertices, np.ones((k, 3)), np.full(k, 0.2), out=layer),
        ),
        ("composite (2 layers, linear)", lambda: renderer.composite(bg, [layer, layer], out=out3)),
        (
            "composite_encoded (2 layers, sRGB)",
            lambda: renderer.composite_encoded(bg8, [layer, layer], "srgb", out=out8),
        ),
    ]
    for name, fn in cases:
        best, median = _time(fn, args.repeat)
        print(f"{name:48s} best {best * 1e3:8.1f} ms   median {median * 1e3:8.1f} ms")
    renderer.release()


if __name__ == "__main__":
    main()
