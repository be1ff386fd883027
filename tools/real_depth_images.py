#!/usr/bin/env python3
"""Make the README's real-depth images (issue 16), 1:1 crops, through the ``rainify`` CLI.

* ``docs/images/real_depth_holes_before_after.png``: the stereo-hole scene of
  ``tests/e2e/real_depth_scene.py`` at 640 x 360: the plate | ``--holes sky`` (how rainify
  treated holes before: veils and speckles of sky fog) | the default fill.
* ``docs/images/sample_crops_before_after.png``: the sample street, frame 13, ``--rain
  heavy``: two crops, plate left, rain right.

Run from the repository root: ``python tools/real_depth_images.py [--out docs/images]``.
It also prints how many pixels of the filled render differ from a render of the true,
hole-free depth (0 when the fill recovers this scene's planes exactly).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "e2e"))

from real_depth_scene import write_scene  # noqa: E402

GAP_PX = 4


def _rainify(*args) -> None:
    subprocess.run(
        [sys.executable, "-m", "compositor", *map(str, args), "--no-progress"], check=True, cwd=REPO
    )


def _read_rgb8(path: Path) -> np.ndarray:
    return oiio.ImageBuf(str(path)).get_pixels(oiio.UINT8)[..., :3]


def _write_rgb8(path: Path, image: np.ndarray) -> None:
    image = np.ascontiguousarray(image)
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise SystemExit(f"{path}: cannot write ({oiio.geterror()})")
    out.open(str(path), oiio.ImageSpec(image.shape[1], image.shape[0], 3, oiio.UINT8))
    out.write_image(image)
    out.close()


def _side_by_side(images: list[np.ndarray], rows: slice, cols: slice) -> np.ndarray:
    parts = []
    for i, img in enumerate(images):
        if i:
            parts.append(np.full((rows.stop - rows.start, GAP_PX, 3), 255, np.uint8))
        parts.append(img[rows, cols])
    return np.concatenate(parts, axis=1)


def hole_scene_image(work: Path, out: Path) -> None:
    s = write_scene(work, scale=4)
    common = [s["photo"], "--mask", s["mask"], "--materials", s["materials"], "--env", s["env"]]
    common += ["--rain", "heavy", "--seed", "1"]
    for name, extra in [("sky", ["--holes", "sky"]), ("fill", []), ("truth", [])]:
        depth = s["truth"] if name == "truth" else s["depth"]
        _rainify(*common, "--depth", depth, *extra, "-o", work / f"holes_{name}.png")
    plate, sky, fill, truth = (
        _read_rgb8(p)
        for p in (s["photo"], work / "holes_sky.png", work / "holes_fill.png", work / "holes_truth.png")
    )
    differ = int((np.abs(fill.astype(int) - truth.astype(int)).max(axis=2) > 0).sum())
    print(f"filled render vs the true depth's: {differ} pixels differ", file=sys.stderr)
    _write_rgb8(
        out / "real_depth_holes_before_after.png",
        _side_by_side([plate, sky, fill], slice(60, 300), slice(0, 440)),
    )


def sample_image(work: Path, out: Path) -> None:
    from compositor import io

    street = REPO / "samples" / "street"
    still = work / "street13.png"
    _rainify(
        street / "street.mp4",
        "--depth",
        street / "depth.exr",
        "--mask",
        street / "mask.png",
        "--materials",
        street / "materials.toml",
        "--env",
        street / "env.exr",
        "--rain",
        "heavy",
        "--preview",
        "13",
        "-o",
        still,
    )
    source = io.open_source(str(street / "street.mp4"))
    plate = (np.clip(io.linear_to_srgb(source.read(12)), 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
    rain = _read_rgb8(still)
    top = _side_by_side([plate, rain], slice(40, 240), slice(20, 340))  # the car against the wall
    bottom = _side_by_side([plate, rain], slice(120, 320), slice(300, 620))  # road, newspaper, chair
    gap = np.full((GAP_PX, top.shape[1], 3), 255, np.uint8)
    _write_rgb8(out / "sample_crops_before_after.png", np.concatenate([top, gap, bottom], axis=0))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "images")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        hole_scene_image(Path(tmp), args.out)
        sample_image(Path(tmp), args.out)


if __name__ == "__main__":
    main()
