"""A photograph with stereo-like depth (issue 16): the truth, and the depth a stereo
matcher gives of it, with holes along the occlusion edges, a strip of missing data at the
left border, mismatches, and garbage in a real sky."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from e2e_helpers import write_exr, write_png

WIDTH, HEIGHT = 160, 90
FOV_DEG = 60.0
CAMERA_HEIGHT_M = 1.5
WALL_Z_M = 60.0
WALL_TOP_M = 10.0  # above the ground
POST_Z_M = 3.0
POST_COLS = slice(60, 100)
POST_TOP_ROW = 30
#: labels of the mask and their materials
SKY, WALL, GROUND, POST = 0, 1, 2, 3
MATERIALS = '[labels]\n0 = "sky"\n1 = "brick"\n2 = "asphalt"\n3 = "metal"\n'


def _scaled(cols: slice, scale: int) -> slice:
    return slice(cols.start * scale, cols.stop * scale)


def truth_depth(scale: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(depth [m] with +inf in the sky, labels) of the scene, by ray casting at pixel centres.

    A level pinhole camera (x right, y down) 1.5 m above a ground plane; a fronto-parallel
    wall at 60 m, 10 m high; a post at 3 m in front of it (columns 60-99, from row 30 down,
    at ``scale`` 1: the image is 160 x 90 times ``scale``).
    """
    width, height = WIDTH * scale, HEIGHT * scale
    f = 0.5 * width / np.tan(np.radians(FOV_DEG) / 2)
    y = (np.arange(height) + 0.5 - height / 2) / f  # ray direction's y per unit z
    ray_y = np.repeat(y[:, None], width, axis=1)
    with np.errstate(divide="ignore"):
        z_ground = np.where(ray_y > 0, CAMERA_HEIGHT_M / ray_y, np.inf)
    wall_y = WALL_Z_M * ray_y  # the camera-frame height of the ray at the wall (y down)
    on_wall = (wall_y <= CAMERA_HEIGHT_M) & (wall_y >= CAMERA_HEIGHT_M - WALL_TOP_M)
    depth = np.full((height, width), np.inf)
    labels = np.full((height, width), SKY, np.uint8)
    wall = on_wall & (z_ground >= WALL_Z_M)
    depth[wall], labels[wall] = WALL_Z_M, WALL
    ground = np.isfinite(z_ground) & (z_ground < WALL_Z_M)
    depth[ground], labels[ground] = z_ground[ground], GROUND
    post = (slice(POST_TOP_ROW * scale, None), _scaled(POST_COLS, scale))
    depth[post], labels[post] = POST_Z_M, POST
    return depth.astype(np.float32), labels


def stereo_holes(labels: np.ndarray, scale: int = 1) -> np.ndarray:
    """(H, W) bool: where a stereo matcher has no depth (none of it in the sky)."""
    holes = np.zeros(labels.shape, bool)
    top, cols = POST_TOP_ROW * scale, _scaled(POST_COLS, scale)
    holes[top:, cols.start - 8 * scale : cols.start] = True  # occluded left of the post
    holes[top - 4 * scale : top, cols] = True  # above its top edge
    holes[:, : 12 * scale] = True  # the left border the right camera does not see
    rng = np.random.default_rng(16)
    holes |= rng.random(labels.shape) < 0.03  # mismatches
    return holes & (labels != SKY)


def plate(labels: np.ndarray) -> np.ndarray:
    """An 8-bit photo of the scene: a flat colour per surface with some texture."""
    rng = np.random.default_rng(5)
    colours = {SKY: (170, 180, 195), WALL: (120, 60, 50), GROUND: (60, 62, 66), POST: (40, 60, 110)}
    img = np.zeros(labels.shape + (3,), np.float64)
    for label, colour in colours.items():
        img[labels == label] = colour
    img += rng.normal(0.0, 6.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_scene(out: Path, scale: int = 1) -> dict[str, Path]:
    """Write photo.png, depth.exr (stereo-like), truth.exr, mask.png, materials.toml, env.exr."""
    depth, labels = truth_depth(scale)
    holes = stereo_holes(labels, scale)
    stereo = depth.copy()
    stereo[holes] = np.nan
    rng = np.random.default_rng(7)
    sky = labels == SKY
    garbage = sky & (rng.random(labels.shape) < 0.3)  # matches a stereo matcher invents in the sky
    stereo[garbage] = rng.uniform(4.0, 30.0, garbage.sum())
    stereo[sky & ~garbage] = np.nan
    write_png(out / "photo.png", plate(labels))
    write_exr(out / "depth.exr", stereo, ["Z"])
    write_exr(out / "truth.exr", depth, ["Z"])
    write_png(out / "mask.png", labels)
    (out / "materials.toml").write_text(MATERIALS, encoding="utf-8")
    write_exr(out / "env.exr", np.full((16, 32, 3), 0.6, np.float32), ["R", "G", "B"])
    return {
        "photo": out / "photo.png",
        "depth": out / "depth.exr",
        "truth": out / "truth.exr",
        "mask": out / "mask.png",
        "materials": out / "materials.toml",
        "env": out / "env.exr",
        "holes": holes,
        "labels": labels,
        "truth_depth": depth,
    }
