"""The benchmark: ``rainify bench`` (issue 8). Everything is measured in one run, on one machine.

It prints, as a table and optionally as JSON:

* the floor: decode + encode pass-through of the same video with the same codec settings
  (PyAV, frames converted to RGB arrays and back, which any pixel-touching tool must do);
* rainify end to end at 1080p, 48 frames, 25 mm/h, streaks and splashes, on the sample scene
  rendered at that size: frames/s and the ratio to the floor;
* scaling with rain rate (1, 10, 25, 100 mm/h) and resolution (720p, 1080p, 2160p);
* peak memory (RSS) of whole runs of 48 and 480 frames, each in its own process;
* splash-sampler throughput (the compiled kernels, the numpy reference and the floor of
  drawing 4 uniform numbers per droplet, the wood kernel and that floor best of 3 each,
  alternated), streak-appearance build time;
* first-frame latency of a fresh ``rainify`` command, cold (numba compiles the kernels into an empty
  cache) and warm (compiled kernels read from the cache), and the splash simulation of one
  1080p frame at 25 mm/h on its own (and its first stage, the new impacts);
* one steady-state 1080p frame stage by stage (decode, streak geometry and CPU raster, splash droplets,
  crowns, the droplet-deposition kernel, GL passes with composite and read-back, encode);
* farm scaling: frames/s with 1 and 2 spawned worker processes, and the speed-up.

Scenes are generated into a temporary folder with ``samples/street/make_sample.py`` logic.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

RESOLUTIONS = {"720p": (1280, 720), "1080p": (1920, 1080), "2160p": (3840, 2160)}


def _make_scene(folder: Path, width: int, height: int, frames: int) -> dict[str, str]:
    """Write the sample street at the given size; returns the input paths."""
    import importlib.util

    script = Path(__file__).resolve().parent.parent / "samples" / "street" / "make_sample.py"
    if not script.is_file():  # installed package: the sample script ships in the sdist only
        raise FileNotFoundError(f"{script} not found: run the benchmark from a source checkout")
    spec = importlib.util.spec_from_file_location("_rainify_make_sample", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(
        ["--width", str(width), "--height", str(height), "--frames", str(frames), "--out", str(folder)]
    )
    return {
        "input": str(folder / "street.mp4"),
        "depth": str(folder / "depth.exr"),
        "mask": str(folder / "mask.png"),
        "materials": str(folder / "materials.toml"),
        "env": str(folder / "env.exr"),
    }


def passthrough_floor(video: str, output: str, *, codec: str = "libx264", crf: int = 18) -> float:
    """Seconds to decode ``video`` and encode every frame again (RGB arrays in between)."""
    import av

    t0 = time.perf_counter()
    src = av.open(video)
    vin = src.streams.video[0]
    dst = av.open(output, "w")
    vout = dst.add_stream(codec, rate=vin.average_rate or Fraction(24))
    vout.width, vout.height, vout.pix_fmt = vin.codec_context.width, vin.codec_context.height, "yuv420p"
    from .io._video import X264_RC_LOOKAHEAD

    vout.options = {"crf": str(crf)}
    if codec == "libx264":  # the same encoder settings as rainify's VideoSink
        vout.options = {**vout.options, "rc-lookahead": str(X264_RC_LOOKAHEAD)}
    for frame in src.decode(video=0):
        rgb = frame.to_ndarray(format="rgb24")
        for packet in vout.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
            dst.mux(packet)
    for packet in vout.encode():
        dst.mux(packet)
    dst.close()
    src.close()
    return time.perf_counter() - t0


def _run_job_timed(paths: dict, output: str, **settings) -> tuple[float, int]:
    from .pipeline import run_job
    from .settings import RenderJob

    job = RenderJob(output=output, progress=False, **paths, **settings)
    t0 = time.perf_counter()
    result = run_job(job)
    return time.perf_counter() - t0, len(result.frames_written)


def _command_args(paths: dict, output: str, frames: str, rain_rate: float) -> list[str]:
    """The ``rainify`` arguments of a main job on ``paths`` (``compositor.cli.main``'s argv)."""
    argv = ["composite", paths["input"], "-o", output, "--rain-rate", f"{rain_rate:g}", "--frames", frames]
    for key in ("depth", "mask", "materials", "env"):
        if paths.get(key):
            argv += [f"--{key}", paths[key]]
    return [*argv, "--no-progress"]


def _peak_rss_of_run(paths: dict, output: str, frames: int, rain_rate: float) -> float:
    """Peak RSS [MiB] of a whole ``rainify`` command (the CLI, as a user runs it) in a fresh
    process.

    Read from the child's own ``VmHWM`` (Linux): ``ru_maxrss`` is not used because a child
    started by fork + exec keeps the parent's high-water mark in it.
    """
    code = (
        "import sys, json\n"
        "from compositor.cli import main\n"
        "rc = main(json.loads(sys.argv[1]))\n"
        "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM:')][0]\n"
        "print(int(hwm.split()[1]))\n"
        "sys.exit(rc)\n"
    )
    args = _command_args(paths, output, f"1-{frames}", rain_rate)
    package_parent = str(Path(__file__).resolve().parent.parent)
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join(filter(None, [package_parent, os.environ.get("PYTHONPATH")]))
    )
    out = subprocess.run(  # cwd: "-c" puts it first on sys.path, so another checkout there would win
        [sys.executable, "-c", code, json.dumps(args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=package_parent,
    )
    if out.returncode != 0:
        raise RuntimeError(f"the memory run of {frames} frames failed:\n{out.stderr[-2000:]}")
    return int(out.stdout.strip().splitlines()[-1]) / 1024.0


def run_benchmark(
    *, quick: bool = False, memory_frames: tuple[int, ...] = (48, 480), workdir: str | None = None
) -> dict:
    """Run every measurement and return them as a dict (see module docstring)."""
    from .gl.context import gl_renderer_name
    from .splash.sampler import benchmark_sampler

    results: dict = {
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "gl": gl_renderer_name(),
        }
    }
    tmp = tempfile.TemporaryDirectory(prefix="rainify-bench-", dir=workdir)
    base = Path(tmp.name)
    n = 12 if quick else 48
    w, h = RESOLUTIONS["1080p"]
    scene = _make_scene(base / "1080p", w, h, max(n, max(memory_frames) if memory_frames else n))
    floor_s = passthrough_floor(scene["input"], str(base / "floor.mp4"))
    total_frames = _count_frames(scene["input"])
    results["floor_fps"] = total_frames / floor_s
    t, k = _run_job_timed(scene, str(base / "e2e.mp4"), rain_rate=25.0, frames=f"1-{n}")
    floor_n = floor_s * n / total_frames
    results["end_to_end_1080p_25mm"] = {
        "frames": k,
        "seconds": t,
        "fps": k / t,
        "ratio_to_floor": t / floor_n,
    }
    # first-frame latency: a whole job of one frame (scene load, appearance, GL setup, one frame)
    t1, _ = _run_job_timed(scene, str(base / "one.mp4"), rain_rate=25.0, frames="1")
    results["first_frame_latency_s"] = t1
    numba_cache = base / "numba-cache"  # empty: the first process compiles, the second reads it
    results["first_frame_latency_fresh_process_s"] = {
        "cold": _first_frame_in_fresh_process(scene, str(base / "cold.mp4"), numba_cache),
        "warm": _first_frame_in_fresh_process(scene, str(base / "warm.mp4"), numba_cache),
    }
    results["splash_simulation_1080p_25mm_s"] = splash_simulation_seconds(scene, frames=4 if quick else 8)
    results["impact_sampling_1080p_25mm_s"] = impact_sampling_seconds(scene, frames=8 if quick else 16)
    results["frame_stages_1080p_25mm_s"] = frame_stage_seconds(scene, frames=4 if quick else 8)
    rates = {}
    m = 4 if quick else 12
    for rate in (1.0, 10.0, 25.0, 100.0):
        t, k = _run_job_timed(scene, str(base / f"rate{rate:g}.mp4"), rain_rate=rate, frames=f"1-{m}")
        rates[f"{rate:g}"] = k / t
    results["fps_by_rain_rate_1080p"] = rates
    results["cost_100_over_10"] = rates["10"] / rates["100"]
    seq_scene = dict(scene, depth=_depth_sequence(scene["depth"], base / "depth-seq", m))
    t, k = _run_job_timed(seq_scene, str(base / "depthseq.mp4"), rain_rate=25.0, frames=f"1-{m}")
    results["depth_sequence_1080p_25mm"] = {
        "frames": k,
        "fps": k / t,
        "cost_over_static": rates["25"] / (k / t),
    }
    res = {}
    for name, (rw, rh) in RESOLUTIONS.items():
        if quick and name == "2160p":
            continue
        folder = base / name
        sc = scene if name == "1080p" else _make_scene(folder, rw, rh, m)
        t, k = _run_job_timed(sc, str(base / f"res{name}.mp4"), rain_rate=25.0, frames=f"1-{m}")
        res[name] = k / t
    results["fps_by_resolution_25mm"] = res
    results["peak_rss_mib"] = {
        str(f): _peak_rss_of_run(scene, str(base / f"mem{f}.mp4"), f, 25.0) for f in memory_frames
    }
    from .farm.scaling import measure_scaling
    from .settings import RenderJob

    scaling_job = RenderJob(output=str(base / "scale.####.exr"), progress=False, rain_rate=25.0, **scene)
    scaling = measure_scaling(scaling_job, list(range(1, m + 1)), workers=(1, 2))
    results["scaling"] = {
        f"{r['workers']} worker(s)": f"{r['frames_per_s']:.2f} frames/s (x{r['speedup']:.2f})"
        for r in scaling["runs"]
    }
    per_impact = {m: _droplets_per_impact(m) for m in ("wood", "plastic")}
    wood_s, uniforms_s = _wood_and_uniforms_seconds(per_impact["wood"], pairs=1 if quick else 3)
    results["splash_sampler_impacts_per_s"] = 1e5 / wood_s
    results["splash_sampler_impacts_per_s_numpy"] = benchmark_sampler(backend="numpy")
    results["splash_sampler_impacts_per_s_plastic"] = benchmark_sampler("plastic")
    results["splash_sampler_droplets_per_impact"] = per_impact
    results["four_uniforms_per_droplet_wood_100k_s"] = uniforms_s
    results["splash_sampler_by_preset"] = sampler_by_preset(n_events=10_000 if quick else 100_000)
    results["streak_appearance_build_s"] = _appearance_build_seconds(scene)
    results["self_peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    tmp.cleanup()
    return results


def _first_frame_in_fresh_process(paths: dict, output: str, numba_cache_dir: Path) -> float:
    """Wall time [s] of a one-frame ``rainify`` command (the CLI, as a user runs it) in a new
    Python process, from its start (imports, kernel compilation or cache reads, scene, streak
    database, GL, one frame) to its exit, with numba's cache in ``numba_cache_dir``."""
    code = "import sys, json\nfrom compositor.cli import main\nsys.exit(main(json.loads(sys.argv[1])))\n"
    args = _command_args(paths, output, "1", 25.0)
    package_parent = str(Path(__file__).resolve().parent.parent)
    env = dict(
        os.environ,
        NUMBA_CACHE_DIR=str(numba_cache_dir),
        PYTHONPATH=os.pathsep.join(filter(None, [package_parent, os.environ.get("PYTHONPATH")])),
    )
    t0 = time.perf_counter()
    out = subprocess.run(  # cwd: as in _peak_rss_of_run, the code measured is this package's
        [sys.executable, "-c", code, json.dumps(args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=package_parent,
    )
    seconds = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"the first-frame run failed:\n{out.stderr[-2000:]}")
    return seconds


def splash_simulation_seconds(
    paths: dict, *, frames: int = 8, warmup: int = 4, rain_rate: float = 25.0
) -> float:
    """Mean seconds of the splash simulation of one frame (``FrameRenderer.prepare``'s
    splash part: the frame's new impacts, their landing search and sampler, the positions of
    every flying droplet at the sub-frame times with their view and surface tests, crowns).

    Frames 1..``warmup`` are simulated first (the first frame also regenerates the ~15
    earlier frames whose droplets still fly, and compiles or loads the kernels); the next
    ``frames`` are timed one after another, as a render runs them.
    """
    from .pipeline import FrameRenderer, Scene
    from .settings import RenderJob

    job = RenderJob(output="unused.mp4", progress=False, streaks=False, rain_rate=rain_rate, **paths)
    scene = Scene.load(job)
    renderer = FrameRenderer(scene)
    try:
        sim = renderer._splash_simulator(scene.index_of(scene.frame_numbers[0]))
        numbers = scene.frame_numbers[: warmup + frames]
        for k in numbers[:warmup]:
            sim.droplets_for_exposure(k)
            sim.crowns_for_exposure(k)
        t0 = time.perf_counter()
        for k in numbers[warmup:]:
            sim.droplets_for_exposure(k)
            sim.crowns_for_exposure(k)
        return (time.perf_counter() - t0) / max(1, len(numbers) - warmup)
    finally:
        renderer.release()


def impact_sampling_seconds(paths: dict, *, frames: int = 16, rain_rate: float = 25.0) -> float:
    """Mean seconds of one frame's rain impacts (``RainImpactField.sample``: the per-tile
    Poisson counts, pixels, positions, times, drop sizes), the first stage of the splash
    simulation, over frames 1..``frames`` after one untimed frame."""
    from .pipeline import FrameRenderer, Scene
    from .settings import RenderJob

    job = RenderJob(output="unused.mp4", progress=False, streaks=False, rain_rate=rain_rate, **paths)
    scene = Scene.load(job)
    renderer = FrameRenderer(scene)
    try:
        field = renderer._splash_simulator(scene.index_of(scene.frame_numbers[0]))._rain
        field.sample(0)
        t0 = time.perf_counter()
        for k in range(1, frames + 1):
            field.sample(k)
        return (time.perf_counter() - t0) / frames
    finally:
        renderer.release()


#: The stages of :func:`frame_stage_seconds`, in the order they run.
FRAME_STAGES: tuple[str, ...] = (
    "decode",
    "streaks: geometry and CPU raster",
    "splash droplets",
    "crowns",
    "droplet deposition (CPU kernel)",
    "GL passes + composite + read-back",
    "encode",
)


def frame_stage_seconds(
    paths: dict, *, frames: int = 8, warmup: int = 4, rain_rate: float = 25.0
) -> dict[str, float]:
    """Mean seconds per steady-state frame of each stage of :data:`FRAME_STAGES`, run one
    after another on one thread (a render overlaps the prepare stages, streak geometry to
    droplet deposition, with the rest on a worker thread: their sum is not the render's frame
    time).

    The plate is decoded to code values and the result encoded with rainify's settings, as
    ``run_job`` does for a video; "droplet deposition" is the droplets' split into capsules
    and point energies (``gl._paths.split_droplet_paths``: the numba kernel ``deposit_paths``
    on the CPU), "streaks: geometry and CPU raster" the drops of the exposure and their
    capsules (``DropField.batch``, ``gl.streaks.split_streaks``) and, under software GL, their
    rasterising on the CPU (``gl._raster``, as the prepare thread does), "crowns" their sheets and the
    triangles' packing (``gl.sheets.checked_sheets``), all parts of ``FrameRenderer.prepare``
    (which makes the streaks on a thread of their own meanwhile); "GL passes" is
    ``FrameRenderer.render_codes``.
    Frames 1..``warmup`` run untimed first (kernels, caches, earlier births), except for
    "encode": x264 encodes ~20 frames behind what it is given (its lookahead and frame
    threads), so it is every write and the final flush, divided by
    all the frames written.
    """
    from . import io
    from .gl.sheets import checked_sheets
    from .pipeline import FrameInputs, FrameRenderer, Scene
    from .settings import RenderJob

    job = RenderJob(output="unused.mp4", progress=False, rain_rate=rain_rate, **paths)
    scene = Scene.load(job)
    renderer = FrameRenderer(scene)
    spent = dict.fromkeys(FRAME_STAGES, 0.0)

    def timed(stage, fn, *args, **kwargs):
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        spent[stage] += time.perf_counter() - t
        return out

    numbers = scene.frame_numbers[: warmup + frames]
    with tempfile.TemporaryDirectory(prefix="rainify-stages-") as tmp:
        src = scene.source
        sink = io.open_sink(
            str(Path(tmp) / "stages.mp4"),
            width=src.width,
            height=src.height,
            fps=src.fps_fraction,
            transfer=src.transfer,
        )

        try:
            sim = renderer._splash_simulator(scene.index_of(numbers[0]))
            plates = src.iter_codes([scene.index_of(n) for n in numbers])
            for i, n in enumerate(numbers):
                if i == warmup:
                    spent.update({k: 0.0 for k in FRAME_STAGES if k != "encode"})
                _, codes = timed("decode", next, plates)
                # what prepare does, on this thread: the occlusion tiles, then the streaks
                scene_z, tiles = timed("streaks: geometry and CPU raster", renderer._occlusion, n)
                # and, where the renderer rasterises streaks on the CPU, their layer
                streaks, segments = timed(
                    "streaks: geometry and CPU raster", renderer._streaks, n, tiles, scene_z
                )
                droplets, particles = timed("splash droplets", sim.droplets_for_exposure, n)
                crowns = timed("crowns", sim.crowns_for_exposure, n)
                sheets = timed("crowns", checked_sheets, *crowns.sheets()) if crowns.n_triangles else None
                paths = timed("droplet deposition (CPU kernel)", renderer._droplet_paths, n, droplets)
                inputs = FrameInputs(n, streaks, droplets, crowns, particles, None, paths, segments, sheets)
                out = timed(
                    "GL passes + composite + read-back",
                    renderer.render_codes,
                    n,
                    codes,
                    inputs,
                    transfer=src.transfer,
                    dtype=sink.code_dtype,
                )
                timed("encode", sink.write_codes, out, n)
            timed("encode", sink.close)
        finally:
            renderer.release()
    per_frame = {k: v / max(1, len(numbers) - warmup) for k, v in spent.items()}
    per_frame["encode"] = spent["encode"] / max(1, len(numbers))
    return per_frame


def _droplets_per_impact(material: str, alpha_deg: float = 30.0) -> float:
    """Mean droplets per splash of ``material`` at ``alpha_deg`` (the sampler's work per impact)."""
    import numpy as np

    from .splash import load_material, sample_splashes

    s = sample_splashes(load_material(material), alpha_deg, np.random.default_rng(0), n_events=2000)
    return s.n_droplets / s.n_events


def _count_frames(video: str) -> int:
    import av

    with av.open(video) as c:
        return sum(1 for _ in c.decode(video=0))


def _appearance_build_seconds(paths: dict) -> float:
    from . import io
    from .rain.appearance import build_streak_appearance

    env = io.read_envmap(paths["env"], np.array([0.0, -1.0, 0.0]))
    t0 = time.perf_counter()
    build_streak_appearance(env, np.array([0.0, 1.0, 0.0]), 1 / 48, cache_dir=None)
    return time.perf_counter() - t0


def sampler_by_preset(n_events: int = 100_000, names=None, alpha_deg: float = 30.0) -> dict:
    """Seconds to sample ``n_events`` impacts at ``alpha_deg`` for every preset (or ``names``).

    Returns ``{name: {"droplets_per_impact": ..., "seconds": ..., "seconds_per_100k": ...}}``;
    one run each, in chunks of 10,000 impacts (:func:`~compositor.splash.sampler.benchmark_sampler`).
    """
    from .splash.model import preset_names
    from .splash.sampler import benchmark_sampler

    out = {}
    for name in names or preset_names():
        rate = benchmark_sampler(name, alpha_deg, n_events, chunk_events=10_000)
        out[name] = {
            "droplets_per_impact": _droplets_per_impact(name, alpha_deg),
            "seconds": n_events / rate,
            "seconds_per_100k": 1e5 / rate,
        }
    return out


def _sampler_presets_line(r: dict) -> list[str]:
    by = r.get("splash_sampler_by_preset")
    if not by:
        return []
    secs = {k: v["seconds_per_100k"] for k, v in by.items()}
    slow = max(secs, key=secs.get)
    fast = min(secs, key=secs.get)
    under = sum(v < 2.0 for v in secs.values())
    return [
        f"  all {len(secs)} presets, 100,000 impacts at 30°: median {np.median(list(secs.values())):.2f} s, "
        f"{under} of {len(secs)} under 2 s; fastest {fast} {secs[fast]:.2f} s "
        f"({by[fast]['droplets_per_impact']:.0f} droplets per impact), slowest {slow} {secs[slow]:.2f} s "
        f"({by[slow]['droplets_per_impact']:.0f})"
    ]


def _wood_and_uniforms_seconds(droplets_per_impact: float, pairs: int) -> tuple[float, float]:
    """Seconds of the wood sampler on 100,000 impacts at 30° and of drawing 4 uniforms for as
    many droplets with numpy, each the best of ``pairs`` runs, the two alternated.

    Issue 17's target is their ratio. This machine's speed drifts by tens of percent within
    minutes (the uniform draw alone took 0.51 s and 0.79 s in two bench runs of the same code,
    docs/performance.md), so two single runs minutes apart compare the moments more than the
    code; runs side by side, best of each, compare the code.
    """
    from .splash.sampler import benchmark_sampler, benchmark_uniforms

    n_droplets = int(round(1e5 * droplets_per_impact))
    kernel_s, uniforms_s = [], []
    for _ in range(max(1, int(pairs))):
        kernel_s.append(1e5 / benchmark_sampler())
        uniforms_s.append(benchmark_uniforms(n_droplets))
    return min(kernel_s), min(uniforms_s)


def _sampler_detail(r: dict) -> list[str]:
    per = r.get("splash_sampler_droplets_per_impact")
    if not per:
        return []
    rates = {"wood": r["splash_sampler_impacts_per_s"], "plastic": r["splash_sampler_impacts_per_s_plastic"]}
    lines = [
        "  "
        + ", ".join(
            f"{m}: {n:.0f} droplets per impact, 100,000 impacts in {1e5 / rates[m]:.2f} s, "
            f"{1e9 / (rates[m] * n):.0f} ns per droplet"
            for m, n in per.items()
        )
    ]
    if "four_uniforms_per_droplet_wood_100k_s" in r:
        wood_s = 1e5 / rates["wood"]
        base = r["four_uniforms_per_droplet_wood_100k_s"]
        ref = r.get("splash_sampler_impacts_per_s_numpy")
        lines.append(
            f"  wood, 100,000 impacts: kernel {wood_s:.2f} s (serial: one core, no numba threads) = "
            f"{wood_s / base:.1f}x drawing 4 uniforms per droplet with numpy ({base:.2f} s; "
            "best of each, alternated)" + (f"; numpy reference {1e5 / ref:.2f} s" if ref else "")
        )
    return lines


def _fresh_latency_lines(r: dict) -> list[str]:
    lines = []
    fresh = r.get("first_frame_latency_fresh_process_s")
    if fresh:
        lines.append(
            f"first-frame latency, fresh process: cold {fresh['cold']:.2f} s (compiling the kernels), "
            f"warm {fresh['warm']:.2f} s (kernels from the cache)"
        )
    if "splash_simulation_1080p_25mm_s" in r:
        lines.append(
            f"splash simulation, one 1080p frame, 25 mm/h: {r['splash_simulation_1080p_25mm_s']:8.3f} s"
        )
    if "impact_sampling_1080p_25mm_s" in r:
        lines.append(f"  of which the frame's new rain impacts: {r['impact_sampling_1080p_25mm_s']:8.3f} s")
    stages = r.get("frame_stages_1080p_25mm_s")
    if stages:
        total = sum(stages.values())
        lines.append(
            f"one steady-state 1080p frame, 25 mm/h, stage by stage on one thread ({total:.2f} s): "
            + ", ".join(f"{k} {v:.3f} s ({100 * v / total:.0f} %)" for k, v in stages.items())
        )
    return lines


def _depth_sequence(depth_path: str, folder: Path, frames: int, seed: int = 0) -> str:
    """The scene's depth as a per-frame sequence of ``frames`` files, each with its own holes (2 %
    speckle, as a stereo or estimated depth has): every frame's geometry is built, its holes
    filled and its splash births simulated on it, as for real footage with per-frame depth."""
    from .io._images import read_image_raw, write_image

    folder.mkdir(parents=True, exist_ok=True)
    depth = np.asarray(read_image_raw(depth_path), np.float32)
    depth = depth.reshape(depth.shape[0], depth.shape[1], -1)[..., :1]
    rng = np.random.default_rng(seed)
    for k in range(1, frames + 1):
        frame = depth.copy()
        frame[rng.random(frame.shape[:2]) < 0.02] = np.nan
        write_image(str(folder / f"depth.{k:04d}.exr"), frame, channels=["Z"])
    return str(folder / "depth.####.exr")


def _depth_sequence_lines(r: dict) -> list[str]:
    d = r.get("depth_sequence_1080p_25mm")
    if not d:
        return []
    return [
        f"depth sequence (per-frame depth with holes, 1080p, 25 mm/h): {d['fps']:.2f} frames/s, "
        f"{d['cost_over_static']:.2f}x the cost of the static depth"
    ]


def format_results(r: dict) -> str:
    """The benchmark as a plain-text table."""
    e = r["end_to_end_1080p_25mm"]
    lines = [
        f"machine: {r['machine']['cpu']}, {r['machine']['cores']} cores, GL: {r['machine']['gl']}",
        f"floor (decode+encode pass-through, 1080p):   {r['floor_fps']:8.2f} frames/s",
        f"rainify end to end, 1080p, 25 mm/h:           {e['fps']:8.2f} frames/s  "
        f"({e['ratio_to_floor']:.2f}x the floor's time, {e['frames']} frames)",
        f"first-frame latency:                          {r['first_frame_latency_s']:8.2f} s",
        *_fresh_latency_lines(r),
        "fps by rain rate (1080p):  "
        + ", ".join(f"{k} mm/h {v:.2f}" for k, v in r["fps_by_rain_rate_1080p"].items()),
        f"100 mm/h costs {r['cost_100_over_10']:.2f}x what 10 mm/h costs",
        *_depth_sequence_lines(r),
        "fps by resolution (25 mm/h): "
        + ", ".join(f"{k} {v:.2f}" for k, v in r["fps_by_resolution_25mm"].items()),
        "peak RSS: " + ", ".join(f"{k} frames {v:.0f} MiB" for k, v in r["peak_rss_mib"].items()),
        f"splash sampler (alpha = 30°, one core): wood {r['splash_sampler_impacts_per_s']:,.0f} impacts/s, "
        f"plastic {r['splash_sampler_impacts_per_s_plastic']:,.0f} impacts/s",
        *_sampler_detail(r),
        *_sampler_presets_line(r),
        f"streak appearance build: {r['streak_appearance_build_s']:.2f} s",
    ]
    if "scaling" in r:
        s = r["scaling"]
        lines.append("farm scaling: " + ", ".join(f"{k}: {v}" for k, v in s.items()))
    return "\n".join(lines)
