"""A tiny synthetic shot for the farm tests, made on the fly.

64x36 px, 24 frames of a textured PNG plate, a depth EXR (ground plane 1.5 m below a level
camera with a 60 deg field of view, a wall at 12 m above the horizon), and a label mask
(1 = ground, so splashes land on it). About 30 m² of ground is in view, so at 10 mm/h a
frame holds a few hundred impacts: small enough to render in a fraction of a second.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

REPO = Path(__file__).resolve().parents[2]
WIDTH, HEIGHT, N_FRAMES = 64, 36, 24
FOV_DEG, CAMERA_HEIGHT_M, WALL_M = 60.0, 1.5, 12.0
RAIN_RATE_MM_H = 10.0
GROUND_MASK_MAX_M = 6.0  # splashes only on the near ground: keeps the impact count small


def write_image(path: Path, pixels: np.ndarray, fmt, channels: list[str] | None = None) -> None:
    a = np.ascontiguousarray(pixels)
    if a.ndim == 2:
        a = a[..., None]
    spec = oiio.ImageSpec(a.shape[1], a.shape[0], a.shape[2], fmt)
    if channels:
        spec.channelnames = tuple(channels)
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, oiio.geterror()
    out.open(str(path), spec)
    out.write_image(a)
    out.close()


def read_image(path: Path | str) -> dict[str, np.ndarray]:
    """Every channel of an image as float32 (EXR layers included), by channel name."""
    buf = oiio.ImageBuf(str(path))
    assert not buf.has_error, buf.geterror()
    pixels = buf.get_pixels(oiio.FLOAT)
    return {name: pixels[..., i] for i, name in enumerate(buf.spec().channelnames)}


def make_scene(folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20070601)
    focal_px = (WIDTH / 2) / math.tan(math.radians(FOV_DEG) / 2)
    rows = np.arange(HEIGHT) + 0.5 - HEIGHT / 2  # pixel centres below the principal point > 0
    with np.errstate(divide="ignore"):
        ground_z = np.where(rows > 0, CAMERA_HEIGHT_M * focal_px / np.where(rows > 0, rows, 1.0), np.inf)
    depth_col = np.minimum(ground_z, WALL_M)
    depth = np.repeat(depth_col[:, None], WIDTH, axis=1).astype(np.float32)
    write_image(folder / "depth.exr", depth, oiio.FLOAT, ["Z"])
    labels = (depth < GROUND_MASK_MAX_M).astype(np.uint8)
    write_image(folder / "mask.png", labels, oiio.UINT8)
    base = rng.uniform(40, 200, size=(HEIGHT, WIDTH, 3))
    for k in range(1, N_FRAMES + 1):
        shift = np.roll(base, k, axis=1)
        frame = np.clip(shift + rng.normal(0, 4, size=base.shape), 0, 255).astype(np.uint8)
        write_image(folder / f"plate.{k:04d}.png", frame, oiio.UINT8)
    return {
        "dir": folder,
        "input": folder / "plate.####.png",
        "depth": folder / "depth.exr",
        "mask": folder / "mask.png",
    }


@pytest.fixture(scope="session")
def tiny_scene(tmp_path_factory) -> dict[str, Path]:
    return make_scene(tmp_path_factory.mktemp("tiny_shot"))


@pytest.fixture(scope="session")
def cache_dir() -> Path | None:
    """The streak-database cache the renders use: RAINIFY_CACHE if set, else rainify's default.

    The database is content-addressed (its file name is a hash of everything it depends on)
    and written atomically, so sharing the user's cache between test sessions is safe, and
    saves building it (about a minute on two cores) in every session.
    """
    value = os.environ.get("RAINIFY_CACHE")
    return Path(value) if value else None


def job_settings(scene: dict[str, Path], output: Path, **extra) -> dict:
    settings = {
        "input": str(scene["input"]),
        "depth": str(scene["depth"]),
        "mask": str(scene["mask"]),
        "output": str(output),
        "fov": FOV_DEG,
        "rain_rate": RAIN_RATE_MM_H,
        "seed": 11,
        "far": WALL_M,
        "splash_density": 0.2,
        "progress": False,
    }
    settings.update(extra)
    return settings


def write_job(scene: dict[str, Path], output: Path, job_path: Path, **extra) -> Path:
    """A job file rendering the tiny shot to ``output`` (a sequence pattern or a video)."""
    from compositor.farm.jobfile import write_job_file
    from compositor.settings import RenderJob

    job = RenderJob.from_dict(job_settings(scene, output, **extra))
    job_path.parent.mkdir(parents=True, exist_ok=True)
    write_job_file(job, job_path)
    return job_path


def subprocess_env(cache: Path | None, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    if cache is not None:
        env["RAINIFY_CACHE"] = str(cache)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO), *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]]
    )
    env.update(extra)
    return env


def rainify(
    *args, cache: Path | None, check: bool = True, timeout: float = 600, **env_extra
) -> subprocess.CompletedProcess:
    """Run the CLI in a fresh process, as a user (or a farm node) does."""
    proc = subprocess.run(
        [sys.executable, "-m", "compositor", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=subprocess_env(cache, **env_extra),
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"rainify {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def frame_files(folder: Path, stem: str = "rain") -> list[str]:
    """Visible frame files of a sequence in ``folder`` (temporary and hidden files excluded)."""
    return sorted(n for n in os.listdir(folder) if n.startswith(stem + ".") and not n.startswith("."))


def temp_files(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if "rainify-tmp" in n)


@pytest.fixture(scope="session")
def reference(tiny_scene, cache_dir, tmp_path_factory) -> dict:
    """Frames 1-8 rendered in one process, uninterrupted, with the rain and splash passes."""
    out = tmp_path_factory.mktemp("reference")
    job = write_job(tiny_scene, out / "rain.####.exr", out / "job.toml", aov=str(out / "aov.####.exr"))
    rainify("render", job, "--frames", "1-8", cache=cache_dir)
    beauty = {k: read_image(out / f"rain.{k:04d}.exr") for k in range(1, 9)}
    aov = {k: read_image(out / f"aov.{k:04d}.exr") for k in range(1, 9)}
    return {"dir": out, "beauty": beauty, "aov": aov}


def assert_same_frames(folder: Path, reference_frames: dict[int, dict], frames, stem: str = "rain") -> None:
    """Pixel-for-pixel equality of ``folder/stem.####.exr`` with the reference frames."""
    for k in frames:
        got = read_image(folder / f"{stem}.{k:04d}.exr")
        want = reference_frames[k]
        assert sorted(got) == sorted(want), f"frame {k}: channels differ"
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=f"frame {k}, channel {name}")


def cli(capsys, *args) -> tuple[int, str]:
    """Run the CLI entry point in this process; returns (exit status, stderr)."""
    from compositor.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err
