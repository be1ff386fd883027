"""--mask 'm.####.png': per-frame material masks (issue 19), through the CLI, the job file and RenderJob."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from e2e_helpers import rainify, street_job, write_png

from compositor.errors import InputError

SKY, WOOD, NONE, BRICK = 0, 1, 2, 3
MAP = f'[labels]\n{SKY} = "sky"\n{WOOD} = "wood"\n{NONE} = "none"\n{BRICK} = "brick"\n'


def _street_mask(scene) -> np.ndarray:
    buf = oiio.ImageBuf(str(scene["mask"]))
    return buf.get_pixels(oiio.UINT8)[..., 0].astype(np.uint8)


def _surface_as(scene, label: int) -> np.ndarray:
    """The street's mask with every surface one label (its sky stays sky)."""
    m = _street_mask(scene)
    return np.where(m == 0, SKY, label).astype(np.uint8)


def _write_sequence(folder: Path, frames: dict[int, np.ndarray], name="m") -> str:
    folder.mkdir(parents=True, exist_ok=True)
    for k, labels in frames.items():
        write_png(folder / f"{name}.{k:04d}.png", labels)
    return str(folder / f"{name}.####.png")


def _materials(folder: Path) -> Path:
    path = folder / "map.toml"
    path.write_text(MAP)
    return path


def _job(scene, output, mask, materials=None, **settings):
    """A RenderJob of the small street with another mask (and material map)."""
    job = dataclasses.replace(street_job(scene, output, **settings), mask=str(mask))
    return job if materials is None else dataclasses.replace(job, materials=str(materials))


def _render(job):
    import compositor

    return {f.number: f for f in compositor.render(job)}


def _assert_clean_failure(proc, *needles, outputs=(), warnings=False):
    """Exit 2, one error line with ``needles``, no traceback, no ``outputs``; with ``warnings``,
    the notices printed when rendering started may come before it (a frame read mid-render)."""
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    if warnings:
        lines = [ln for ln in lines if not ln.startswith("rainify: warning:")]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    for out in outputs:
        assert not Path(out).exists(), f"{out} was left behind"


def _cli_args(scene, mask, materials, out, *extra):
    return [
        scene["input"], "--depth", scene["depth"], "--mask", mask, "--materials", materials,
        "--env", scene["env"], "-o", out, "--no-progress", *extra,
    ]  # fmt: skip


def _particles(path: Path) -> dict[str, np.ndarray]:
    """The numeric columns of a particle CSV of --export-particles."""
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    numeric = [key for key in (rows[0] if rows else {}) if key != "material"]
    return {key: np.array([float(r[key]) for r in rows]) for key in numeric}


def test_a_label_change_at_frame_3_stops_the_births_there(small_street, tmp_path):
    # frames 1-2: every surface wood; 3-4: no splashing material. Nothing is born on 3-4, and
    # what was born on 1-2 flies on and lands (each frame's births are simulated once, on that
    # frame's own labels): every droplet of frames 3-4 comes from birth frames 1-2, fewer each
    # frame. (Re-simulating the past on frame 3's labels would wipe the droplets in flight.)
    mask = _write_sequence(
        tmp_path, {k: _surface_as(small_street, WOOD if k <= 2 else NONE) for k in (1, 2, 3, 4)}
    )
    out = tmp_path / "rain.mp4"
    aov = tmp_path / "aov.####.exr"
    rainify(
        *_cli_args(small_street, mask, _materials(tmp_path), out),
        "--frames", "1-4", "--rain", "heavy", "--no-streaks", "--aov", aov, "--aov-precision", "float",
        "--export-particles", tmp_path / "p.####.csv",
    )  # fmt: skip
    from compositor.io._aov import read_aov_exr

    alpha = {k: read_aov_exr(tmp_path / f"aov.{k:04d}.exr")["splash.A"] for k in (1, 2, 3, 4)}
    particles = {k: _particles(tmp_path / f"p.{k:04d}.csv") for k in (1, 2, 3, 4)}
    for k in (1, 2):
        assert (alpha[k] > 0).sum() > 20, k  # heavy rain on 160x90 of wood: dozens of droplet pixels
        assert particles[k]["birth_frame"].max() == k  # born in this frame, on wood
    for k in (3, 4):
        born = particles[k].get("birth_frame", np.zeros(0))
        assert born.size == 0 or born.max() <= 2, k  # nothing born on "none"
    n = [particles[k].get("birth_frame", np.zeros(0)).size for k in (2, 3, 4)]
    assert n[0] > n[1] >= n[2], n  # the droplets of frames 1-2 land, none replace them
    assert n[1] > 0 and (alpha[3] > 0).sum() > 20  # frame 3 still shows frame 2's droplets in flight


def test_a_droplet_is_simulated_once_whatever_the_frames_depth(small_street, tmp_path):
    # a depth sequence whose frames differ (the street's depth with 1 % noise per frame, as
    # an estimator's would): a droplet's flight is simulated once, on its birth frame's depth,
    # so each droplet has the same life and birth in every frame that shows it
    buf = oiio.ImageBuf(str(small_street["depth"]))
    depth = buf.get_pixels(oiio.FLOAT)
    rng = np.random.default_rng(3)
    from e2e_helpers import write_exr

    for k in range(1, 7):
        noisy = depth * (1.0 + 0.01 * rng.standard_normal(depth.shape)).astype(np.float32)
        write_exr(tmp_path / f"d.{k:04d}.exr", noisy, ["Z"])
    args = [
        small_street["input"], "--depth", tmp_path / "d.####.exr", "--mask", small_street["mask"],
        "--materials", small_street["materials"], "--env", small_street["env"], "-o", tmp_path / "r.mp4",
        "--no-progress", "--frames", "1-5", "--rain-rate", "25", "--no-streaks",
        "--export-particles", tmp_path / "p.####.csv",
    ]  # fmt: skip
    rainify(*args)
    tables = {k: _particles(tmp_path / f"p.{k:04d}.csv") for k in range(1, 6)}
    seen = 0
    for k in range(1, 5):
        a, b = tables[k], tables[k + 1]
        shared, ia, ib = np.intersect1d(a["id"], b["id"], return_indices=True)
        seen += shared.size
        assert np.array_equal(a["life"][ia], b["life"][ib]), k
        assert np.array_equal(a["birth_frame"][ia], b["birth_frame"][ib]), k
    assert seen > 100  # droplets do fly from one frame into the next


def test_one_mask_image_and_a_sequence_of_it_render_the_same(small_street, tmp_path):
    same = _write_sequence(tmp_path, {k: _street_mask(small_street) for k in range(1, 7)})
    kw = dict(frames="1-3", rain_rate=25.0)
    one = _render(street_job(small_street, tmp_path / "a.mp4", **kw))
    seq = _render(_job(small_street, tmp_path / "b.mp4", same, **kw))
    for n in (1, 2, 3):
        assert np.array_equal(one[n].beauty, seq[n].beauty), n
        assert np.array_equal(one[n].layers["splash"], seq[n].layers["splash"]), n
    assert one[2].layers["splash"][..., 3].max() > 0  # there are splashes to compare


def test_a_chunk_renders_the_frames_of_the_whole_shot(small_street, tmp_path):
    # the mask changes at frame 3 (wood -> brick): a farm chunk 3-4 starts from mask file 3
    mask = _write_sequence(
        tmp_path, {k: _surface_as(small_street, WOOD if k <= 2 else BRICK) for k in range(1, 7)}
    )
    base = dict(rain_rate=25.0, materials=str(_materials(tmp_path)))
    whole = _render(_job(small_street, tmp_path / "a.mp4", mask, frames="1-4", **base))
    chunk = _render(_job(small_street, tmp_path / "b.mp4", mask, frames="3-4", **base))
    for n in (3, 4):
        assert np.array_equal(whole[n].beauty, chunk[n].beauty), n
        assert chunk[n].layers["splash"][..., 3].max() > 0  # brick splashes


def test_every_frame_gets_its_labels_and_its_sky(small_street, tmp_path):
    from compositor.pipeline.scene import Scene

    first = _street_mask(small_street)
    second = first.copy()
    second[:40] = SKY  # frame 2: the upper 40 rows are sky, whatever the depth says there
    mask = _write_sequence(tmp_path, {1: first, 2: second})
    job = _job(small_street, tmp_path / "a.mp4", mask)
    scene = Scene.load(job)
    for i, labels in enumerate((first, second)):
        np.testing.assert_array_equal(np.isnan(scene.depth.for_index(i)), labels == SKY)
        np.testing.assert_array_equal(scene.geometry(i).labels, labels)
        np.testing.assert_array_equal(scene.labels_for(i), labels)
    assert (second == SKY).sum() > (first == SKY).sum() + 160 * 10  # the test has a sky that moves


def test_inputs_hash_every_mask_frame(small_street, tmp_path):
    frames = {k: _street_mask(small_street) for k in (1, 2, 3)}
    mask = _write_sequence(tmp_path, frames)
    job = _job(small_street, tmp_path / "a.mp4", mask)
    before = job.pixel_hash()
    write_png(tmp_path / "m.0003.png", frames[3])  # rewritten, the same pixels: the same key
    assert job.pixel_hash() == before
    changed = frames[3].copy()
    changed[50, 50] = 9 if changed[50, 50] != 9 else 1
    write_png(tmp_path / "m.0003.png", changed)  # one pixel of the last frame
    assert job.pixel_hash() != before


def test_the_job_file_resolves_a_mask_pattern(small_street, tmp_path):
    from compositor.farm.jobfile import load_job_file
    from compositor.pipeline.scene import Scene

    _write_sequence(tmp_path / "masks", {k: _street_mask(small_street) for k in range(1, 7)})
    job_path = tmp_path / "job.toml"
    job_path.write_text(
        f'input = "{small_street["input"]}"\ndepth = "{small_street["depth"]}"\n'
        f'materials = "{small_street["materials"]}"\nenv = "{small_street["env"]}"\n'
        'mask = "masks/m.%04d.png"\noutput = "out.mp4"\n'
    )
    job = load_job_file(job_path)
    assert job.mask == str(tmp_path / "masks" / "m.%04d.png")
    scene = Scene.load(job)
    assert scene.mask.n_frames == 6 and not scene.mask.is_static


# ---------------------------------------------------------------------------------- refusals


def test_a_short_mask_sequence_is_refused_before_the_first_frame(small_street, tmp_path):
    mask = _write_sequence(tmp_path, {k: _street_mask(small_street) for k in (1, 2)})
    out = tmp_path / "out" / "rain.mp4"
    proc = rainify(*_cli_args(small_street, mask, small_street["materials"], out), check=False)
    _assert_clean_failure(
        proc, mask, "has 2 mask frames, for the input's frames 1-2", "frames 3-6 have no mask", outputs=[out]
    )
    # the farm finds it before its workers start, in the user's frame numbers
    job = tmp_path / "job.toml"
    job.write_text(
        "".join(f'{k} = "{small_street[k]}"\n' for k in ("input", "depth", "materials", "env"))
        + f'mask = "{mask}"\noutput = "f.####.exr"\nstart_frame = 101\nprogress = false\n'
    )
    proc = rainify("render", job, "--frames", "101-104", "--workers", "2", check=False)
    _assert_clean_failure(proc, "frames 103-104 have no mask", outputs=[tmp_path / "f.0101.exr"])


def test_a_mask_frame_of_another_size_is_named(small_street, tmp_path):
    frames = {k: _street_mask(small_street) for k in (1, 2, 3)}
    frames[2] = frames[2][::2, ::2]
    mask = _write_sequence(tmp_path, frames)
    out = tmp_path / "out" / "rain.mp4"
    proc = rainify(*_cli_args(small_street, mask, small_street["materials"], out), check=False)
    _assert_clean_failure(
        proc, str(tmp_path / "m.0002.png"), "is 80x45 but the video is 160x90", outputs=[out]
    )


def test_a_label_missing_from_the_map_names_its_frame(small_street, tmp_path):
    frames = {k: _surface_as(small_street, WOOD) for k in range(1, 7)}
    frames[3] = frames[3].copy()
    frames[3][60:, :10] = 7  # not in the map: found when frame 3 is read, after frames 1-2 rendered
    mask = _write_sequence(tmp_path, frames)
    out = tmp_path / "out" / "rain.mp4"
    proc = rainify(*_cli_args(small_street, mask, _materials(tmp_path), out), "--frames", "1-4", check=False)
    _assert_clean_failure(
        proc,
        str(tmp_path / "m.0003.png"),
        "labels 7 are not in the material map",
        outputs=[out],
        warnings=True,
    )


def _moving(scene, folder):
    """A forward dolly (the track) and a depth sequence for it (the street's depth per frame)."""
    chan = folder / "dolly.chan"
    chan.write_text("".join(f"{k} 0 0 {-0.05 * (k - 1)} 0 0 0\n" for k in range(1, 7)))
    for k in range(1, 7):
        shutil.copy(scene["depth"], folder / f"depth.{k:04d}.exr")
    return chan, str(folder / "depth.####.exr")


def test_one_mask_image_with_a_moving_camera_is_refused(small_street, tmp_path):
    chan, depth = _moving(small_street, tmp_path)
    out = tmp_path / "out" / "rain.mp4"
    args = _cli_args(small_street, small_street["mask"], small_street["materials"], out)
    args[args.index("--depth") + 1] = depth
    proc = rainify(*args, "--camera", chan, "--no-splashes", check=False)
    _assert_clean_failure(
        proc,
        str(small_street["mask"]),
        "is one mask image but the camera moves (--camera): give a per-frame mask sequence",
        outputs=[out],
    )


def test_one_mask_image_of_one_label_goes_with_a_moving_camera(small_street, tmp_path):
    from compositor.pipeline.scene import Scene

    chan, depth = _moving(small_street, tmp_path)
    write_png(tmp_path / "all.png", np.full((90, 160), WOOD, np.uint8))
    job = dataclasses.replace(
        street_job(small_street, tmp_path / "a.mp4", camera=str(chan), splashes=False),
        mask=str(tmp_path / "all.png"),
        depth=depth,
        materials=str(_materials(tmp_path)),
    )
    scene = Scene.load(job)  # one label everywhere: the same mask for every frame
    assert scene.camera_moves and scene.mask.is_static
    assert scene.labels_for(5) is scene.labels_for(0)
    labels = np.full((90, 160), WOOD, np.uint8)
    labels[0, 0] = NONE  # one pixel of another label: no longer the same for every frame
    write_png(tmp_path / "all.png", labels)
    with pytest.raises(InputError, match="is one mask image but the camera moves"):
        Scene.load(job)
