"""Make the moving-camera sample: a dolly shot down the sample street, with its camera track.

Run from anywhere: ``python samples/dolly/make_dolly.py [--width 640 --height 360 --frames 24]``.
It writes, beside this script:

* ``dolly.mp4``        - the plate: the street of ``samples/street`` seen from a camera that
  dollies forward at ``DOLLY_SPEED_M_S`` (H.264, 24 fps),
* ``depth.####.exr``   - planar z-depth of every frame (channel Z; +inf in the sky),
* ``mask.####.png``    - 8-bit material labels of every frame (the street's labels, which move
  with the camera; label 0 is the sky, so no ``--holes sky`` is needed),
* ``materials.toml``   - label -> material, the street's map (road asphalt, pavement concrete,
  walls brick, the sky ``"sky"``),
* ``dolly.chan``       - the camera track as Nuke exports it (``frame tx ty tz rx ry rz vfov``),
* ``env.exr``          - the street's environment map.

The street's script ray-casts in a world with x right, y up and z *forward* (a left-handed
frame); a matchmove's world is right-handed, so the track's world is the street's with z
flipped: the camera looks down the track's -z (Nuke's convention), tilted down by the
street's 8 degrees (rx = -8), and dollies along -z.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

HERE = Path(__file__).resolve().parent
STREET = HERE.parent / "street" / "make_sample.py"
DOLLY_SPEED_M_S = 1.2
FPS = 24


def _street():
    spec = importlib.util.spec_from_file_location("_rainify_street_sample", STREET)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def camera_z_m(frame: int) -> float:
    """The camera's forward travel at frame ``frame`` (1-based), in the street's world [m]."""
    return DOLLY_SPEED_M_S * (frame - 1) / FPS


def write_chan(path: Path, n_frames: int, width: int, height: int, street) -> None:
    f_px = 0.5 * width / math.tan(math.radians(street.FOV_DEG) / 2)
    vfov_deg = math.degrees(2 * math.atan(0.5 * height / f_px))
    rows = [
        f"{k} 0 {street.CAMERA_HEIGHT_M:.6f} {-camera_z_m(k):.6f} {-street.PITCH_DEG:.6f} 0 0 {vfov_deg:.6f}"
        for k in range(1, n_frames + 1)
    ]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")


def write_mask(path: Path, labels: np.ndarray) -> None:
    """One frame's labels (H, W) uint8 as an 8-bit single-channel PNG (what --mask reads)."""
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(labels.shape[1], labels.shape[0], 1, oiio.UINT8))
    out.write_image(np.ascontiguousarray(labels, np.uint8)[..., None])
    out.close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args(argv)
    street = _street()
    args.out.mkdir(parents=True, exist_ok=True)
    container = av.open(str(args.out / "dolly.mp4"), "w")
    stream = container.add_stream("libx264", rate=Fraction(FPS))
    stream.width, stream.height, stream.pix_fmt = args.width, args.height, "yuv420p"
    stream.options = {"crf": "16"}
    for k in range(1, args.frames + 1):
        origin = np.array([0.0, street.CAMERA_HEIGHT_M, camera_z_m(k)])
        img, depth, labels = street.render_passes(args.width, args.height, origin_m=origin)
        street.write_exr(args.out / f"depth.{k:04d}.exr", depth[..., None], ["Z"])
        write_mask(args.out / f"mask.{k:04d}.png", labels)
        frame = (street.linear_to_srgb(img) * 255 + 0.5).astype(np.uint8)
        for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    street.write_exr(args.out / "env.exr", street.make_envmap(), ["R", "G", "B"])
    write_chan(args.out / "dolly.chan", args.frames, args.width, args.height, street)
    street.write_material_map(args.out / "materials.toml")
    print(f"wrote the dolly sample to {args.out}")


if __name__ == "__main__":
    main()
