"""Helpers of the end-to-end tests: small scenes, EXR/PNG writers, running the CLI."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

REPO = Path(__file__).resolve().parents[2]


def _load_sample_module():
    spec = importlib.util.spec_from_file_location(
        "make_sample", REPO / "samples" / "street" / "make_sample.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def make_small_street(out: Path) -> dict[str, Path]:
    """The sample street at 160x90, 6 frames, with audio."""
    _load_sample_module().main(["--width", "160", "--height", "90", "--frames", "6", "--out", str(out)])
    return {
        "input": out / "street.mp4",
        "depth": out / "depth.exr",
        "mask": out / "mask.png",
        "materials": out / "materials.toml",
        "env": out / "env.exr",
        "dir": out,
    }


def street_job(scene: dict, output: Path, **settings):
    """A RenderJob of a :func:`make_small_street` scene (no progress bar)."""
    from compositor.settings import RenderJob

    paths = {k: str(scene[k]) for k in ("input", "depth", "mask", "materials", "env")}
    return RenderJob(output=str(output), progress=False, **paths, **settings)


def write_exr(path: Path, array: np.ndarray, channels: list[str]) -> None:
    a = np.ascontiguousarray(array, np.float32).reshape(array.shape[0], array.shape[1], len(channels))
    spec = oiio.ImageSpec(a.shape[1], a.shape[0], len(channels), oiio.FLOAT)
    spec.channelnames = tuple(channels)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(a)
    out.close()


def write_png(path: Path, array: np.ndarray, fmt=oiio.UINT8) -> None:
    a = np.ascontiguousarray(array)
    if a.ndim == 2:
        a = a[..., None]
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(a.shape[1], a.shape[0], a.shape[2], fmt))
    out.write_image(a)
    out.close()


def read_exr_channels(path: Path) -> dict[str, np.ndarray]:
    buf = oiio.ImageBuf(str(path))
    pixels = buf.get_pixels(oiio.FLOAT)
    names = buf.spec().channelnames
    return {name: pixels[..., i] for i, name in enumerate(names)}


def rainify(*args: str, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the CLI as a user does, in a fresh process."""
    proc = subprocess.run(
        [sys.executable, "-m", "compositor", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"rainify {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def street_args(scene: dict) -> list:
    """INPUT and the --depth/--mask/--materials/--env flags of a scene from make_small_street."""
    return [
        scene["input"],
        "--depth",
        scene["depth"],
        "--mask",
        scene["mask"],
        "--materials",
        scene["materials"],
        "--env",
        scene["env"],
    ]
