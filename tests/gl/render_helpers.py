"""Helpers of the render tests: the GL-vs-numpy tolerance table and tiny test inputs."""

from __future__ import annotations

import numpy as np

#: GL (float32, any driver) vs numpy (float64) reference, per pass: (atol, rtol) on the
#: premultiplied layers, whose values are O(1). Software GL (llvmpipe) differs only by
#: float32 rounding (measured: <= 2e-6); the margin leaves room for other drivers.
TOLERANCES: dict[str, tuple[float, float]] = {
    "streaks": (5e-5, 1e-4),
    "droplets": (5e-5, 1e-4),
    "sheets": (1e-5, 1e-5),
    "composite": (1e-5, 1e-5),
}

#: Hardware texture filtering on GPUs interpolates with 8-bit weights (an error up to 1/512
#: of the difference between neighbouring texels): the textured passes (streak texture,
#: droplet sprite) get this relative tolerance there. The test textures vary by at most
#: 10x between neighbours, so 2 % bounds it.
GPU_FILTER_RTOL: float = 2e-2
_TEXTURED = ("streaks", "droplets")


def _software_gl() -> bool:
    from compositor.gl import gl_renderer_name

    name = gl_renderer_name().lower()
    return "llvmpipe" in name or "softpipe" in name


def assert_pass_close(kind: str, actual: np.ndarray, expected: np.ndarray) -> None:
    atol, rtol = TOLERANCES[kind]
    if kind in _TEXTURED and not _software_gl():
        rtol = GPU_FILTER_RTOL
    np.testing.assert_allclose(actual, expected, atol=atol, rtol=rtol)


def disc_sprite(size: int, radiance, supersample: int = 8) -> np.ndarray:
    """A (size, size, 4) sprite: constant radiance, A = the disc's coverage of each texel."""
    sub = (np.arange(size * supersample) + 0.5) / (size * supersample) * 2.0 - 1.0
    inside = (sub[None, :] ** 2 + sub[:, None] ** 2) <= 1.0
    cover = inside.reshape(size, supersample, size, supersample).mean((1, 3))
    sprite = np.empty((size, size, 4))
    sprite[..., :3] = np.asarray(radiance, float)
    sprite[..., 3] = cover
    return sprite


def constant_textures(radiance, layers: int = 1, rows: int = 4, cols: int = 3) -> np.ndarray:
    """(layers, rows, cols, 3) streak textures of one radiance."""
    return np.broadcast_to(np.asarray(radiance, np.float32), (layers, rows, cols, 3)).copy()


def streak_batch(start, end, radius, layer=0, weight=1.0):
    """A StreakBatch from array-likes (broadcast per drop)."""
    from compositor.gl import StreakBatch

    start = np.atleast_2d(np.asarray(start, np.float32))
    end = np.atleast_2d(np.asarray(end, np.float32))
    n = start.shape[0]
    return StreakBatch(
        start,
        end,
        np.broadcast_to(np.asarray(radius, np.float32), (n,)).copy(),
        np.broadcast_to(np.asarray(layer, np.int32), (n,)).copy(),
        np.broadcast_to(np.asarray(weight, np.float32), (n,)).copy(),
    )


def random_streaks(rng: np.random.Generator, n: int, layers: int = 1, radius_m=(0.002, 0.04)):
    """n falling drops in front of a 60-degree camera, 0.4..6 m away, some moving in depth.

    The radii are exaggerated (up to 4 cm) so that a 64x48 image shows discs of a few pixels
    as well as sub-pixel ones.
    """
    z = rng.uniform(0.4, 6.0, n)
    xy = rng.uniform(-0.5, 0.5, (n, 2)) * z[:, None]
    start = np.c_[xy, z]
    motion = np.c_[rng.normal(0, 0.05, n), rng.uniform(0.05, 0.3, n), rng.normal(0, 0.2, n)]
    return streak_batch(
        start, start + motion, rng.uniform(*radius_m, n), rng.integers(0, layers, n), rng.uniform(0.3, 1.0, n)
    )


def ballistic_droplets(
    rng: np.random.Generator,
    n: int,
    n_sub: int,
    radius_m=(0.004, 0.02),
    speed_m_s: float = 1.5,
    exposure_s: float = 1 / 60,
):
    """n splash droplets flying under gravity (+y is down), sampled at the S slot centres."""
    from compositor.gl import DropletBatch

    p0 = np.c_[rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(0.8, 2.5, n)]
    p0[:, :2] *= p0[:, 2:3]
    v0 = rng.normal(0.0, speed_m_s, (n, 3)) * [1.0, 1.0, 0.3]
    t = (np.arange(n_sub) + 0.5) / n_sub * exposure_s
    g = np.array([0.0, 9.81, 0.0])
    pos = p0[None] + t[:, None, None] * v0[None] + 0.5 * t[:, None, None] ** 2 * g
    return DropletBatch(
        pos.astype(np.float32),
        rng.uniform(*radius_m, n).astype(np.float32),
        rng.uniform(0.5, 1.0, n).astype(np.float32),
    )


def subpixel_droplets(camera, rng, n=600, z=4.0):
    """n still droplets at depth z, 0.1 .. 0.45 px in radius (3 sub-frame samples each)."""
    from compositor.gl import DropletBatch

    xy_px = rng.uniform(3, [camera.width - 3, camera.height - 3], (n, 2))
    pos = np.c_[(xy_px - [camera.cx, camera.cy]) / camera.fx * z, np.full(n, z)][None]
    radius = rng.uniform(0.007, 0.03, n)  # 0.1 .. 0.45 px at 4 m: merged into point energies
    return DropletBatch(
        np.repeat(pos, 3, axis=0).astype(np.float32),
        radius.astype(np.float32),
        rng.uniform(0.5, 1.0, n).astype(np.float32),
    )


def both_droplets(camera, rng):
    """30 droplets drawn as sprites, then 600 sub-pixel ones merged into point energies."""
    from compositor.gl import DropletBatch

    big = ballistic_droplets(rng, 30, 3, radius_m=(0.02, 0.05), speed_m_s=2.0)
    small = subpixel_droplets(camera, rng)
    assert big.radius_m.size == 30  # the first 30 droplets are drawn as sprites
    pos = np.concatenate([big.positions_cam_m, small.positions_cam_m], axis=1)
    return DropletBatch(
        pos.astype(np.float32),
        np.concatenate([big.radius_m, small.radius_m]).astype(np.float32),
        np.concatenate([big.weight, small.weight]).astype(np.float32),
    )


def layered_scene(renderer, camera, rng):
    """Sprite, streak textures and a wall at 3 m set on ``renderer``; returns (background, fog)."""
    sprite = disc_sprite(16, [1.4, 1.1, 0.8])
    sprite[..., :3] *= rng.uniform(0.5, 1.5, (16, 16, 1))
    renderer.set_droplet_sprite(sprite)
    renderer.set_streak_textures(constant_textures([0.9, 1.0, 1.2], layers=2))
    depth = np.full((camera.height, camera.width), 3.0)
    depth[:, 40:] = np.inf  # the left of the image is a wall at 3 m, in front of the 4 m droplets
    renderer.set_scene_depth(depth)
    background = rng.uniform(0.0, 2.0, (camera.height, camera.width, 3)).astype(np.float32)
    a = rng.uniform(0.0, 0.6, (camera.height, camera.width, 1))
    fog = np.concatenate([a * [0.7, 0.75, 0.8], a], -1).astype(np.float32)
    return background, fog
