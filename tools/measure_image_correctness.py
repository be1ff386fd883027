"""Measure what issue 15 names on the sample street: the passes' energy after the alpha clamp
with the pipeline's default level of detail against the unthinned render of the same seed,
the saturated pixels of each, and the single-pixel specks among the splash pass's lit blobs.

Run from a source checkout::

    PYTHONPATH=$PWD python tools/measure_image_correctness.py [--width 640 --height 360]
        [--rain-rate 25] [--frames 10,11,12] [--crops /tmp/crops]

The scene is made by ``samples/street/make_sample.py`` at the size asked for (the bundled one
at 640x360). "Unthinned" is the same job with the drop field's budget above its expected
drop count and the splash level of detail off (every splash drawn with weight 1): the
render the thinning stands in for. The frames are rendered through ``FrameRenderer.render``
(the layers read back after the clamp, as ``--aov`` writes them).

With ``--chunks K`` the unthinned render is made in K parts that fit in memory (the whole
unthinned field of the 640x360 street, 21.6 M drops and 8.4 M droplets a frame, took > 14 GB
in one piece): the drop field as K depth ranges of equal volume between the job's near and far planes (each an
unthinned DropField of its own, the same Poisson field in law), the splashes as the K
groups of impacts whose own uniform variate (``lod_uniform``) is in [j/K, (j+1)/K), each
with weight 1 (the unthinned splashes, partitioned). Each part's pass is drawn and read back;
the parts' layers are added and clamped once, as one pass would be. That equals the one-pass
render where no part is clamped on its own: each part's clamp loss is printed
(``*_part_clamp_loss_max``) to show it. The default render's passes are drawn the same way
(streaks: ``render_streaks``, no fog; splashes: ``render_droplets`` with the crowns), so
only the level of detail differs.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: Alpha from which a pixel counts as saturated (the clamp binds at 1; float32 sums of
#: many splats reach 1 - 1e-4 without a drop covering the pixel for the whole exposure).
SATURATED_ALPHA = 0.999

#: Alpha from which a splash pixel counts as lit for the blob statistics: 1/255, the
#: smallest alpha that changes an 8-bit code over a bright plate.
LIT_ALPHA = 1.0 / 255.0


def speck_fraction(alpha: np.ndarray, lit: float = LIT_ALPHA) -> tuple[float, int]:
    """Fraction of the 8-connected blobs of pixels with alpha > ``lit`` that are one pixel.

    Parameters
    ----------
    alpha : (H, W) ndarray

    Returns
    -------
    (fraction, number of blobs)
    """
    from scipy import ndimage

    labels, n = ndimage.label(alpha > lit, structure=np.ones((3, 3)))
    if n == 0:
        return 0.0, 0
    sizes = np.bincount(labels.reshape(-1))[1:]
    return float(np.count_nonzero(sizes == 1)) / n, int(n)


def _scene_paths(width: int, height: int, folder: Path) -> dict[str, str]:
    if (width, height) == (640, 360):
        base = ROOT / "samples" / "street"
        return {k: str(base / f) for k, f in _FILES.items()}
    from compositor.bench import _make_scene

    return _make_scene(folder, width, height, 24)


_FILES = {
    "input": "street.mp4",
    "depth": "depth.exr",
    "mask": "mask.png",
    "materials": "materials.toml",
    "env": "env.exr",
}


def _renderers(paths: dict, rain_rate: float, seed: int, unthinned: bool = True, light: bool = False):
    """(default FrameRenderer, unthinned FrameRenderer or None) of the same job.

    With ``light`` the reference is lightly thinned instead (weights <= ~10: the drop field's
    budget a tenth of its expected drops, the splash keep floor 0.1 and no splash budget), for
    a machine where the unthinned field (21.6 M drops and 16.6 M droplets a frame on the
    640x360 street at 25 mm/h; ~10 min of simulation per frame on 2 cores) is too slow."""
    from compositor import RenderJob
    from compositor.impacts import SplashSettings, SplashSimulator
    from compositor.pipeline import SPLASH_LOD_MIN_RADIUS_PX, FrameRenderer, Scene
    from compositor.rain.field import DropField

    job = RenderJob(output="/tmp/unused.mp4", rain_rate=rain_rate, seed=seed, **paths)
    scene = Scene.load(job)
    default = FrameRenderer(scene)
    if not unthinned:
        return scene, default, None
    full = FrameRenderer(scene)
    f = default._field
    expected = float(sum(s.expected_in_view for s in f._slabs)) if hasattr(f, "_slabs") else 0.0
    full._field = DropField(
        scene.intrinsics,
        scene.up_cam,
        full.rain_rate_mm_h,
        seed=seed,
        wind_m_s=tuple(full.wind_m_s),
        near_m=job.near,
        far_m=job.far,
        max_drops=int(expected / 10) if light else int(4 * expected) + 1_000_000,
    )
    geometry = scene.geometry(0)
    base = default._splash_simulator(0)
    full._splash = SplashSimulator(
        geometry,
        full.rain_rate_mm_h,
        scene.fps,
        full.exposure_s,
        seed=seed,
        wind_m_s=full.wind_m_s,
        settings=SplashSettings(
            lod=light, lod_min_radius_px=SPLASH_LOD_MIN_RADIUS_PX, lod_min_keep_fraction=0.1
        ),
        crown_radiance_rgb=base.crown_radiance_rgb,
    )
    full._splash_geometry = geometry
    return scene, default, full


def measure(
    width: int,
    height: int,
    rain_rate: float,
    frames: list[int],
    seed: int,
    crops: Path | None,
    unthinned: bool = True,
    light: bool = False,
):
    with tempfile.TemporaryDirectory() as tmp:
        paths = _scene_paths(width, height, Path(tmp))
        scene, default, full = _renderers(paths, rain_rate, seed, unthinned, light)
        stats = {"default": [], "unthinned": []}
        which = (("default", default), ("unthinned", full)) if unthinned else (("default", default),)
        for k in frames:
            bg = scene.source.read(scene.index_of(k))
            for name, r in which:
                with _clamp_spy() as sums:
                    out = r.render(k, bg)
                row = {}
                # the passes' alpha sums before and after the clamp (rain, then splash)
                for layer, (before, after) in zip(("rain", "splash"), sums, strict=False):
                    row[f"{layer}_clamp_loss"] = 1.0 - after / before if before > 0 else 0.0
                for layer in ("rain", "splash"):
                    a = out.layers[layer][..., 3]
                    row[f"{layer}_alpha_mean"] = float(a.mean(dtype=np.float64))
                    row[f"{layer}_saturated"] = float(np.mean(a >= SATURATED_ALPHA))
                frac, n = speck_fraction(out.layers["splash"][..., 3])
                row["splash_specks"], row["splash_blobs"] = frac, n
                stats[name].append(row)
                if crops is not None:
                    _write_crops(crops, name, k, bg, out)
        for _, r in which:
            r.release()
    return _summary({k: v for k, v in stats.items() if v})


class _clamp_spy:
    """Record (alpha sum before, after) of every clamp_alpha_inplace call of the renderer."""

    def __enter__(self):
        from compositor.gl import composite, droplets, targets

        self._modules = (targets, droplets, composite)  # the renderer's modules that clamp
        self._orig, self.sums = targets.clamp_alpha_inplace, []

        def spy(layer):
            before = float(layer[..., 3].sum(dtype=np.float64))
            self._orig(layer)
            self.sums.append((before, float(layer[..., 3].sum(dtype=np.float64))))

        for module in self._modules:
            module.clamp_alpha_inplace = spy
        return self.sums

    def __exit__(self, *exc):
        for module in self._modules:
            module.clamp_alpha_inplace = self._orig


def _summary(stats: dict) -> dict:
    out = {}
    for name, rows in stats.items():
        out[name] = {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}
    if "unthinned" not in out:
        return out
    d, u = out["default"], out["unthinned"]
    for layer in ("rain", "splash"):
        if f"{layer}_alpha_mean" not in u:
            continue
        out[f"{layer}_alpha_ratio"] = d[f"{layer}_alpha_mean"] / max(u[f"{layer}_alpha_mean"], 1e-30)
        out[f"{layer}_saturated_excess"] = d[f"{layer}_saturated"] - u[f"{layer}_saturated"]
    return out


def _write_crops(folder: Path, name: str, k: int, bg, out) -> None:
    from compositor import io

    folder.mkdir(parents=True, exist_ok=True)
    io.write_image(str(folder / f"{name}_{k}_beauty.png"), io.linear_to_srgb(np.clip(out.beauty, 0, 1)))
    splash = out.layers["splash"]
    io.write_image(str(folder / f"{name}_{k}_splash.png"), io.linear_to_srgb(np.clip(splash[..., :3], 0, 1)))


def _parts_split(job_near: float, job_far: float, chunks: int) -> list[tuple[float, float]]:
    """K depth ranges [m] between near and far holding equal frustum volumes (equal drops)."""
    cubes = np.linspace(job_near**3, job_far**3, chunks + 1)
    edges = np.cbrt(cubes)
    return list(zip(edges[:-1], edges[1:], strict=True))


def measure_chunked(width, height, rain_rate, frames, seed, chunks, passes=("rain", "splash")):
    """Default vs unthinned rain and splash passes, the unthinned one in ``chunks`` parts
    (module docstring). Returns the summary of :func:`_summary` plus the parts' clamp losses."""
    from unittest import mock

    from compositor import RenderJob
    from compositor.impacts import SplashSettings, SplashSimulator, _births, _crowns
    from compositor.pipeline import SPLASH_LOD_MIN_RADIUS_PX, FrameRenderer, Scene
    from compositor.rain.field import DropField

    with tempfile.TemporaryDirectory() as tmp:
        paths = _scene_paths(width, height, Path(tmp))
        job = RenderJob(output="/tmp/unused.mp4", rain_rate=rain_rate, seed=seed, **paths)
        scene = Scene.load(job)
        fr = FrameRenderer(scene)
        r = fr.renderer
        stats = {"default": [], "unthinned": []}
        part_loss = {"rain": 0.0, "splash": 0.0}
        for k in frames:
            inputs, _ = fr._begin(k, None)
            row_d, row_u = {}, {}
            if "rain" in passes and inputs.streaks is not None:
                with _clamp_spy() as sums:
                    layer = r.render_streaks(inputs.streaks).copy()
                row_d["rain_clamp_loss"] = 1.0 - sums[0][1] / max(sums[0][0], 1e-30)
                _layer_stats(row_d, "rain", layer)
                acc = np.zeros_like(layer, np.float64)
                for near_m, far_m in _parts_split(job.near, job.far, chunks):
                    part = DropField(
                        scene.intrinsics,
                        scene.up_cam,
                        fr.rain_rate_mm_h,
                        seed=seed,
                        wind_m_s=tuple(fr.wind_m_s),
                        near_m=near_m,
                        far_m=far_m,
                        max_drops=10**12,  # above any expected count: no slab is thinned
                    )
                    batch = part.batch(k / scene.fps, fr.exposure_s, fr._appearance)
                    # every slab kept whole: weights n V_box / N_k = 1 up to the Poisson draw of N_k
                    assert float(batch.weight.max(initial=1.0)) < 1.1, "an unthinned part is thinned"
                    with _clamp_spy() as sums:
                        acc += r.render_streaks(batch)
                    part_loss["rain"] = max(part_loss["rain"], 1.0 - sums[0][1] / max(sums[0][0], 1e-30))
                    del part, batch
                _layer_stats(row_u, "rain", _clamped(acc))
            if "splash" in passes and inputs.droplets is not None:
                with _clamp_spy() as sums:
                    layer = _splash_layer(fr, inputs.droplets, inputs.crowns)
                row_d["splash_clamp_loss"] = 1.0 - sums[0][1] / max(sums[0][0], 1e-30)
                _layer_stats(row_d, "splash", layer)
                sim = fr._splash_simulator(scene.index_of(k))
                acc = np.zeros_like(layer, np.float64)
                for j in range(chunks):
                    lo, hi = j / chunks, (j + 1) / chunks
                    part = SplashSimulator(
                        sim.geometry,
                        fr.rain_rate_mm_h,
                        scene.fps,
                        fr.exposure_s,
                        seed=seed,
                        wind_m_s=fr.wind_m_s,
                        settings=SplashSettings(lod=False, lod_min_radius_px=SPLASH_LOD_MIN_RADIUS_PX),
                        crown_radiance_rgb=sim.crown_radiance_rgb,
                    )

                    def group(simulator, imp, lo=lo, hi=hi):
                        u = np.asarray(imp.lod_uniform)
                        return ((u >= lo) & (u < hi)).astype(np.float64)

                    def crown_group(simulator, radius_px, uniform, lo=lo, hi=hi):
                        u = np.asarray(uniform)
                        return ((u >= lo) & (u < hi)).astype(np.float64)

                    with (
                        mock.patch.object(_births, "event_weights", group),
                        mock.patch.object(_crowns, "crown_weights", crown_group),
                    ):
                        droplets, _ = part.droplets_for_exposure(k)
                        crowns = part.crowns_for_exposure(k)
                    with _clamp_spy() as sums:
                        acc += _splash_layer(fr, droplets, crowns)
                    part_loss["splash"] = max(part_loss["splash"], 1.0 - sums[0][1] / max(sums[0][0], 1e-30))
                    del part, droplets, crowns
                _layer_stats(row_u, "splash", _clamped(acc))
            stats["default"].append(row_d)
            stats["unthinned"].append(row_u)
            print(json.dumps({"frame": k, "default": row_d, "unthinned": row_u}), file=sys.stderr, flush=True)
        fr.release()
    out = _summary(stats)
    out["rain_part_clamp_loss_max"] = part_loss["rain"]
    out["splash_part_clamp_loss_max"] = part_loss["splash"]
    return out


def _splash_layer(fr, droplets, crowns) -> np.ndarray:
    """The splash pass as ``FrameRenderer.render`` draws it (analytic paths, crowns)."""
    sheets = crowns.sheets() if crowns is not None and crowns.n_triangles else None
    return fr.renderer.render_droplets(droplets, mode="analytic", merge_subpixel=True, sheets=sheets).copy()


def _clamped(acc: np.ndarray) -> np.ndarray:
    """The renderer's alpha clamp of a premultiplied layer (``clamp_alpha_inplace``), float64."""
    from compositor.gl.targets import clamp_alpha_inplace

    out = acc.astype(np.float32)
    clamp_alpha_inplace(out)
    return out


def _layer_stats(row: dict, name: str, layer: np.ndarray) -> None:
    a = layer[..., 3]
    row[f"{name}_alpha_mean"] = float(a.mean(dtype=np.float64))
    row[f"{name}_saturated"] = float(np.mean(a >= SATURATED_ALPHA))
    if name == "splash":
        row["splash_specks"], row["splash_blobs"] = speck_fraction(a)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--rain-rate", type=float, default=25.0)
    ap.add_argument("--frames", default="10,11,12")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--crops", type=Path, default=None, help="write beauty and splash PNGs here")
    ap.add_argument("--no-unthinned", action="store_true", help="only the default render (specks)")
    ap.add_argument("--light", action="store_true", help="a lightly thinned reference (weights <= ~10)")
    ap.add_argument("--chunks", type=int, default=0, help="the unthinned render in this many parts")
    ap.add_argument("--passes", default="rain,splash", help="with --chunks: which passes to measure")
    args = ap.parse_args(argv)
    frames = [int(x) for x in args.frames.split(",")]
    if args.chunks:
        passes = tuple(args.passes.split(","))
        result = measure_chunked(
            args.width, args.height, args.rain_rate, frames, args.seed, args.chunks, passes
        )
        print(json.dumps(result, indent=1))
        return 0
    result = measure(
        args.width,
        args.height,
        args.rain_rate,
        frames,
        args.seed,
        args.crops,
        not args.no_unthinned,
        args.light,
    )
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
