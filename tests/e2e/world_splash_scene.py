"""A synthetic crane-dolly-pan over a flat ground plane, for the world-locked splash tests.

Everything here is computed from the camera motion written down below, independently of
rainify's track readers and geometry: the per-frame world-from-camera matrices (written as a
CSV track, OpenCV camera axes, world y-up), the planar depth of the ground plane y = 0 seen
through each frame's pose, a textured plate and a one-material mask.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from e2e_helpers import write_exr, write_png

WIDTH, HEIGHT = 160, 90
FOCAL_PX = 140.0
FRAMES = range(1, 9)
#: The track has one pose past the last plate, as a matchmove of a longer take does: the last
#: frame's shutter then moves as the others' (past its end a track holds its last pose).
TRACK_FRAMES = range(1, 10)
#: The motion, per frame: a crane up (the ground's camera-frame height changes, so a
#: camera-locked splash leaves the plane), a dolly forward and a pan about the vertical.
HEIGHT0_M = 1.6
CRANE_M_PER_FRAME = 0.06
DOLLY_M_PER_FRAME = 0.15
PAN_DEG_PER_FRAME = 1.5
TILT_DEG = 35.0  # looking down: the whole view is ground


def world_from_camera(frame: float) -> np.ndarray:
    """(4, 4) the camera at (fractional) ``frame``: OpenCV axes (x right, y down, z forward), world y-up.

    A constant-rate pan and a linear translation: the slerp / linear interpolation of the
    track between frames is exact for it, so this holds at sub-frame times too.
    """
    t = float(frame) - FRAMES[0]
    s, c = np.sin(np.radians(TILT_DEG)), np.cos(np.radians(TILT_DEG))
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])  # columns: x', y' (down), z' (forward)
    level = np.diag([1.0, -1.0, -1.0])  # a level camera looking down world -z
    a = np.radians(PAN_DEG_PER_FRAME * t)
    pan = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    m = np.eye(4)
    m[:3, :3] = pan @ level @ tilt
    m[:3, 3] = [0.0, HEIGHT0_M + CRANE_M_PER_FRAME * t, -DOLLY_M_PER_FRAME * t]
    return m


def ground_depth(frame: int) -> np.ndarray:
    """(H, W) planar depth [m] of the plane y = 0 through the pixel centres of ``frame``."""
    m = world_from_camera(frame)
    u = (np.arange(WIDTH) + 0.5 - WIDTH / 2) / FOCAL_PX
    v = (np.arange(HEIGHT) + 0.5 - HEIGHT / 2) / FOCAL_PX
    rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((HEIGHT, WIDTH))), axis=-1)
    dy = rays @ m[1, :3]  # world y of each ray (its camera z is 1)
    z = -m[1, 3] / dy
    assert np.all(z > 0), "the view must be all ground"
    return z


def make_scene(out: Path, *, seed: int = 3) -> dict[str, str]:
    """Plates, depth sequence, CSV track, mask and material map under ``out``."""
    rng = np.random.default_rng(seed)
    for n in FRAMES:
        write_exr(out / f"depth.{n:04d}.exr", ground_depth(n).astype(np.float32), ["Z"])
        plate = 90 + rng.integers(0, 40, (HEIGHT, WIDTH, 1)) + np.zeros((1, 1, 3), np.int64)
        write_png(out / f"plate.{n:04d}.png", plate.astype(np.uint8))
    write_png(out / "mask.png", np.ones((HEIGHT, WIDTH), np.uint8))
    (out / "materials.toml").write_text('[labels]\n1 = "asphalt"\n')
    header = "frame," + ",".join(f"m{i}{j}" for i in range(4) for j in range(4))
    rows = [f"{n}," + ",".join(f"{v:.17g}" for v in world_from_camera(n).reshape(-1)) for n in TRACK_FRAMES]
    (out / "dolly.csv").write_text("\n".join([header, *rows]) + "\n")
    return {
        "input": str(out / "plate.####.png"),
        "depth": str(out / "depth.####.exr"),
        "mask": str(out / "mask.png"),
        "materials": str(out / "materials.toml"),
        "camera": str(out / "dolly.csv"),
    }
