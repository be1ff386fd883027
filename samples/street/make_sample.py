"""Make the bundled sample scene: a wet street like EGSR07 Fig. 15, with its passes.

Run from anywhere: ``python samples/street/make_sample.py [--width 640 --height 360 --frames 24]``.
It writes, beside this script:

* ``street.mp4``   - the "wet scene without rain" video (H.264, 24 fps, with a quiet audio track),
* ``depth.exr``    - planar z-depth in metres (channel Z; +inf in the sky, which the map names "sky"),
* ``mask.png``     - 8-bit material labels,
* ``materials.toml`` - label -> material,
* ``env.exr``      - a lat-long environment map (overcast sky, street lamps, dark ground).

The scene is ray-cast analytically from textured quads, so depth, mask and image agree
exactly: asphalt road and concrete pavement, a brick wall, a car with a metal hood (10°)
and a glass windshield inclined 50° (EGSR07 §7's car), a newspaper at 30° and a plastic
chair. World frame: y up, metres; the camera is 1.5 m above the road, pitched down 8°.
"""

from __future__ import annotations

import argparse
import math
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import OpenImageIO as oiio

HERE = Path(__file__).resolve().parent
CAMERA_HEIGHT_M = 1.5
PITCH_DEG = 8.0
FOV_DEG = 60.0

# label: (material name for the map, description)
LABELS = {
    0: ("sky", "sky: no surface, the full rain fog"),
    1: ("asphalt", "road"),
    2: ("concrete", "pavement"),
    3: ("brick", "wall"),
    4: ("metal", "car body"),
    5: ("metal", "car hood, 10°"),
    6: ("glass", "windshield, 50°"),
    7: ("paper", "newspaper, 30°"),
    8: ("plastic", "chair"),
    9: ("none", "tyres and windows"),
}


def _quad(origin, e1, e2, label, albedo, pattern=None):
    return dict(
        o=np.array(origin, float),
        e1=np.array(e1, float),
        e2=np.array(e2, float),
        label=label,
        albedo=np.array(albedo, float),
        pattern=pattern,
    )


def _box(x0, x1, y0, y1, z0, z1, label, albedo, pattern=None):
    """Five faces of an axis-aligned box (no bottom)."""
    return [
        _quad((x0, y0, z0), (x1 - x0, 0, 0), (0, y1 - y0, 0), label, albedo, pattern),  # front (z0)
        _quad((x0, y0, z1), (x1 - x0, 0, 0), (0, y1 - y0, 0), label, albedo, pattern),  # back
        _quad((x0, y0, z0), (0, 0, z1 - z0), (0, y1 - y0, 0), label, albedo, pattern),  # left
        _quad((x1, y0, z0), (0, 0, z1 - z0), (0, y1 - y0, 0), label, albedo, pattern),  # right
        _quad((x0, y1, z0), (x1 - x0, 0, 0), (0, 0, z1 - z0), label, albedo, pattern),  # top
    ]


def _inclined(x0, x1, y_low, z_low, run_m, angle_deg, label, albedo, pattern=None):
    """A quad rising away from the camera (+z) at ``angle_deg`` from horizontal."""
    a = math.radians(angle_deg)
    length = run_m / math.cos(a)
    return _quad(
        (x0, y_low, z_low),
        (x1 - x0, 0, 0),
        (0, length * math.sin(a), length * math.cos(a)),
        label,
        albedo,
        pattern,
    )


def scene_quads():
    q = []
    q.append(_quad((-30, 0, 0.0), (31.5, 0, 0), (0, 0, 60), 1, (0.06, 0.06, 0.065), "asphalt"))
    q.append(_quad((1.5, 0.12, 0.0), (30, 0, 0), (0, 0, 60), 2, (0.22, 0.21, 0.2), "slabs"))
    q.append(_quad((1.5, 0.0, 0.0), (0, 0.12, 0), (0, 0, 60), 2, (0.2, 0.19, 0.18), None))  # kerb
    q.append(_quad((-30, 0, 14.0), (60, 0, 0), (0, 3.2, 0), 3, (0.30, 0.11, 0.07), "brick"))
    # car, front toward the camera; body, hood (10°), windshield (50°), roof
    q += _box(-2.4, -0.6, 0.35, 0.85, 5.0, 9.2, 4, (0.35, 0.02, 0.03))
    q.append(_inclined(-2.4, -0.6, 0.85, 5.0, 1.3, 10.0, 5, (0.40, 0.03, 0.04)))
    hood_top = 0.85 + 1.3 * math.tan(math.radians(10))
    q.append(_inclined(-2.35, -0.65, hood_top, 6.3, 0.55, 50.0, 6, (0.02, 0.025, 0.03)))
    roof_y = hood_top + 0.55 * math.tan(math.radians(50))
    q.append(_quad((-2.35, roof_y, 6.85), (1.7, 0, 0), (0, 0, 1.6), 4, (0.35, 0.02, 0.03)))
    q.append(_quad((-2.35, hood_top, 6.3), (0, 0, 2.15), (0, roof_y - hood_top, 0), 9, (0.02, 0.02, 0.025)))
    q.append(_quad((-0.65, hood_top, 6.3), (0, 0, 2.15), (0, roof_y - hood_top, 0), 9, (0.02, 0.02, 0.025)))
    for zc in (5.6, 8.5):  # tyres
        q += _box(-2.45, -2.35, 0.0, 0.6, zc - 0.33, zc + 0.33, 9, (0.015, 0.015, 0.015))
        q += _box(-0.65, -0.55, 0.0, 0.6, zc - 0.33, zc + 0.33, 9, (0.015, 0.015, 0.015))
    # newspaper at 30° on the pavement, leaning on a low box
    q.append(_inclined(0.7, 1.35, 0.12, 3.6, 0.45, 30.0, 7, (0.55, 0.55, 0.52), "print"))
    # plastic chair: seat, back, legs
    q += _box(2.3, 2.8, 0.55, 0.6, 5.2, 5.7, 8, (0.45, 0.45, 0.42))
    q.append(_quad((2.3, 0.6, 5.7), (0.5, 0, 0), (0, 0.5, 0.05), 8, (0.45, 0.45, 0.42)))
    for x in (2.32, 2.74):
        for z in (5.22, 5.64):
            q += _box(x, x + 0.04, 0.12, 0.55, z, z + 0.04, 8, (0.4, 0.4, 0.38))
    return q


def _pattern(name, u, v, e1n, e2n, rng_img):
    if name == "asphalt":
        return 0.75 + 0.5 * rng_img
    if name == "slabs":
        su, sv = (u * e1n / 0.6) % 1.0, (v * e2n / 0.6) % 1.0
        joint = (su < 0.03) | (sv < 0.03)
        return np.where(joint, 0.5, 0.9 + 0.2 * rng_img)
    if name == "brick":
        row = np.floor(v * e2n / 0.075)
        su = (u * e1n / 0.22 + 0.5 * (row % 2)) % 1.0
        sv = (v * e2n / 0.075) % 1.0
        mortar = (su < 0.05) | (sv < 0.12)
        return np.where(mortar, 1.8, 0.8 + 0.4 * rng_img)
    if name == "print":
        lines = ((v * e2n / 0.012) % 1.0) < 0.45
        cols = ((u * e1n / 0.1) % 1.0) < 0.9
        return np.where(lines & cols, 0.55, 1.0)
    return np.ones_like(u)


def camera_rays(width, height):
    f = 0.5 * width / math.tan(math.radians(FOV_DEG) / 2)
    xs = (np.arange(width) + 0.5 - width / 2) / f
    ys = (np.arange(height) + 0.5 - height / 2) / f
    cam = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None], np.ones((height, width))), -1)
    p = math.radians(PITCH_DEG)
    # camera (x right, y down, z fwd) -> world (x right, y up, z fwd), pitched down by p
    r = np.array([[1, 0, 0], [0, -math.cos(p), -math.sin(p)], [0, -math.sin(p), math.cos(p)]])
    world = cam @ r.T
    return cam, world, f


def render_passes(width, height, seed=7, origin_m=None):
    """Plate (linear RGB), planar depth and labels seen from ``origin_m`` (default: the
    sample's camera, 1.5 m above the road at z = 0; samples/dolly moves it)."""
    rng = np.random.default_rng(seed)
    cam, world, f = camera_rays(width, height)
    origin = np.array([0.0, CAMERA_HEIGHT_M, 0.0]) if origin_m is None else np.asarray(origin_m, float)
    t_best = np.full((height, width), np.inf)
    label = np.zeros((height, width), np.uint8)
    albedo = np.zeros((height, width, 3))
    normal_up = np.zeros((height, width))
    noise = rng.random((height, width))
    for q in scene_quads():
        n = np.cross(q["e1"], q["e2"])
        denom = world @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((q["o"] - origin) @ n) / denom
        hit = origin + world * t[..., None] - q["o"]
        e1n, e2n = np.linalg.norm(q["e1"]), np.linalg.norm(q["e2"])
        u = hit @ q["e1"] / e1n**2
        v = hit @ q["e2"] / e2n**2
        ok = (t > 1e-3) & (t < t_best) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        t_best = np.where(ok, t, t_best)
        label[ok] = q["label"]
        tex = _pattern(q["pattern"], u, v, e1n, e2n, noise) if q["pattern"] else np.ones_like(u)
        albedo[ok] = q["albedo"] * tex[ok, None]
        nn = n / np.linalg.norm(n)
        normal_up[ok] = abs(nn[1])
    depth = t_best * cam[..., 2]  # planar z: ray parameter times the camera-frame z of the ray
    depth[~np.isfinite(t_best)] = np.inf
    sky = ~np.isfinite(t_best)
    elev = np.clip(-cam[..., 1] / np.linalg.norm(cam, axis=-1) + math.radians(PITCH_DEG), -1, 1)
    sky_rgb = np.stack([0.55 + 0.25 * elev, 0.6 + 0.25 * elev, 0.68 + 0.3 * elev], -1)
    # wet look: diffuse from the overcast sky (more on up-facing surfaces), darkened albedo
    irradiance = 0.55 + 0.6 * normal_up
    img = albedo[..., :] * irradiance[..., None] * 1.4
    img[sky] = sky_rgb[sky]
    return img.astype(np.float32), depth.astype(np.float32), label


def make_envmap(height=64):
    w = 2 * height
    rows = (np.arange(height) + 0.5) / height
    elev = (0.5 - rows) * math.pi
    env = np.zeros((height, w, 3), np.float32)
    sky = np.clip(np.sin(elev), 0, 1)[:, None]
    env[:] = np.where(
        elev[:, None, None] > 0,
        (np.array([0.55, 0.6, 0.7]) + 0.5 * sky[..., None]) * np.ones((1, w, 1)),
        np.array([0.05, 0.05, 0.055]),
    )
    # two street lamps ahead-left and ahead-right, 20° up
    az = ((np.arange(w) + 0.5) / w - 0.5) * 2 * math.pi
    for a0, e0 in ((-0.5, 0.35), (0.7, 0.3)):
        d2 = (az[None, :] - a0) ** 2 + (elev[:, None] - e0) ** 2
        env += (40.0 * np.exp(-d2 / (2 * 0.03**2)))[..., None] * np.array([1.0, 0.85, 0.6])
    return env


def write_exr(path, array, channels):
    spec = oiio.ImageSpec(array.shape[1], array.shape[0], len(channels), oiio.FLOAT)
    spec.channelnames = tuple(channels)
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(np.ascontiguousarray(array.reshape(array.shape[0], array.shape[1], len(channels))))
    out.close()


def linear_to_srgb(x):
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def write_video(path, img_linear, n_frames, fps=24, seed=3):
    rng = np.random.default_rng(seed)
    h, w = img_linear.shape[:2]
    container = av.open(str(path), "w")
    stream = container.add_stream("libx264", rate=Fraction(fps))
    stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
    stream.options = {"crf": "16", "preset": "medium"}
    audio = container.add_stream("aac", rate=44100)
    audio.layout = "mono"
    for k in range(n_frames):
        flicker = 1.0 + 0.01 * math.sin(2 * math.pi * k / n_frames)
        grain = rng.normal(0, 0.004, img_linear.shape)
        frame = (linear_to_srgb(img_linear * flicker + grain) * 255 + 0.5).astype(np.uint8)
        for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    # quiet pink-ish noise: the street's ambience, so audio pass-through can be checked
    n = int(44100 * n_frames / fps)
    white = rng.normal(0, 1, n)
    pink = np.convolve(white, np.ones(32) / 32, mode="same") * 0.05
    samples = pink.astype(np.float32)[None, :]
    for start in range(0, n, 1024):
        chunk = np.ascontiguousarray(samples[:, start : start + 1024])
        af = av.AudioFrame.from_ndarray(chunk, format="fltp", layout="mono")
        af.sample_rate = 44100
        af.pts = start
        for packet in audio.encode(af):
            container.mux(packet)
    for packet in audio.encode():
        container.mux(packet)
    container.close()


def write_material_map(path):
    lines = ["# Material map of the sample street: mask label -> EGSR07 splash material.", "[labels]"]
    for label, (material, what) in LABELS.items():
        lines.append(f'{label} = "{material}"   # {what}')
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    img, depth, label = render_passes(args.width, args.height)
    write_exr(args.out / "depth.exr", depth[..., None], ["Z"])
    write_exr(args.out / "env.exr", make_envmap(), ["R", "G", "B"])
    out = oiio.ImageOutput.create(str(args.out / "mask.png"))
    out.open(str(args.out / "mask.png"), oiio.ImageSpec(args.width, args.height, 1, oiio.UINT8))
    out.write_image(label[..., None])
    out.close()
    write_material_map(args.out / "materials.toml")
    write_video(args.out / "street.mp4", img, args.frames)
    print(f"wrote the sample scene to {args.out}")


if __name__ == "__main__":
    main()
