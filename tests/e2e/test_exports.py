"""Particle and splash-event exports through the CLI (issue 18): wood / plastic statistics,
particles agreeing with the splash file, chunks and resumes, bad paths."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from e2e_helpers import REPO, rainify, write_exr, write_png

from compositor.impacts import read_ply
from compositor.scene.camera import Intrinsics, up_from_pitch

W, H, N_FRAMES = 160, 90, 6
CAMERA_HEIGHT_M = 4.0


@pytest.fixture(scope="module")
def split_ground(tmp_path_factory) -> dict:
    """A level ground plane under a camera pitched 35° down: wood on the left half of the image,
    plastic on the right, 6 grey frames; both halves see the same depths, so the same rain."""
    d = tmp_path_factory.mktemp("ground")
    intr = Intrinsics.from_fov(W, H, 60.0)
    up = up_from_pitch(35.0)
    denom = intr.rays() @ up
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = -CAMERA_HEIGHT_M / denom
    ground = (denom < 0) & (depth > 0) & (depth < 40.0)
    depth = np.where(ground, depth, np.nan).astype(np.float32)
    write_exr(d / "depth.exr", depth[..., None], ["Z"])
    labels = np.zeros((H, W), np.uint8)
    labels[:, : W // 2] = 1
    labels[:, W // 2 :] = 2
    labels[~ground] = 0
    write_png(d / "mask.png", labels)
    (d / "materials.toml").write_text('[labels]\n0 = "none"\n1 = "wood"\n2 = "plastic"\n')
    for k in range(1, N_FRAMES + 1):
        write_png(d / f"plate.{k:04d}.png", np.full((H, W, 3), 90, np.uint8))
    return {"dir": d, "ground": ground}


def _args(scene: dict, out: Path, *extra, rate: str = "5") -> list:
    """The CLI arguments; a light rain (5 mm/h) unless the statistics need many splashes."""
    d = scene["dir"]
    return [
        d / "plate.####.png",
        "--depth", d / "depth.exr",
        "--mask", d / "mask.png",
        "--materials", d / "materials.toml",
        "-o", out,
        "--pitch", "35",
        "--rain-rate", rate,
        "--no-streaks",
        "--seed", "3",
        "--max-splashes", "1500",
        "--no-progress",
        *extra,
    ]  # fmt: skip


@pytest.fixture(scope="module")
def exported(split_ground, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("out")
    rainify(
        *_args(
            split_ground,
            out / "rain.####.png",
            "--export-splashes",
            out / "splashes.csv",
            "--export-particles",
            out / "p.####.ply",
            rate="100",
        )  # fmt: skip
    )
    with open(out / "splashes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {"dir": out, "rows": rows}


def _column(rows, name, dtype=float):
    return np.array([dtype(r[name]) for r in rows])


def test_weighted_droplets_per_splash_wood_over_plastic_is_17_02_over_2_57(exported):
    rows = exported["rows"]
    material = np.array([r["material"] for r in rows])
    droplets = _column(rows, "droplets")
    weight = _column(rows, "weight")
    assert set(material) == {"wood", "plastic"}
    assert np.any(weight > 1.0)  # the level of detail thinned far splashes: the weights matter
    mean = {}
    for name in ("wood", "plastic"):
        mine = material == name
        assert mine.sum() > 1000, mine.sum()
        mean[name] = np.sum(weight[mine] * droplets[mine]) / np.sum(weight[mine])
    ratio = mean["wood"] / mean["plastic"]
    # EGSR07 Fig. 12: mu_N 17.02 (wood) and 2.57 (plastic) droplets per sector, head-on; the
    # 10 % of the issue covers plastic's clipping at 0 (sigma_N 1.73: ~2 %) and sampling noise
    assert abs(ratio / (17.02 / 2.57) - 1.0) < 0.10, (ratio, mean)
    # impact speeds are the same on both halves (one rain, the same depths)
    speed = _column(rows, "impact_speed_m_s")
    assert abs(np.median(speed[material == "wood"]) / np.median(speed[material == "plastic"]) - 1) < 0.1


def _expected_droplets(material, alpha_deg, impact_speed_m_s, mu_scale=1.0):
    """E[droplets] of each splash under the model (docs/design.md §5), independent of the sampler's code:
    18 sectors of round(Gaussian(mu, sigma)) clipped at 0, E[max(0, round(Y))] =
    sum_{k>=1} P(Y >= k - 1/2), mu and sigma scaled by (V/V_ref)^2."""
    from scipy import special

    from compositor._constants import REFERENCE_IMPACT_SPEED_M_S
    from compositor.splash.sampler import inclination_fade, sector_centres_deg

    c = (impact_speed_m_s / REFERENCE_IMPACT_SPEED_M_S) ** 2 * inclination_fade(alpha_deg)
    a = np.clip(alpha_deg, 0, 50)[:, None]
    phi = sector_centres_deg()[None, :]
    mu = material.evaluate("mu_N", a, phi) * c[:, None] * mu_scale
    sd = np.maximum(material.evaluate("sigma_N", a, phi), 1e-9) * c[:, None]
    k = np.arange(1, 400)[None, None, :]
    return special.ndtr((mu[..., None] - k + 0.5) / sd[..., None]).sum(axis=(1, 2))


def _weighted_count_ratio(rows, name, mu_scale):
    """(sum w N) / (sum w E[N]) over the splash file's rows of material ``name``, and its
    standard error (the Horvitz-Thompson sum's, from the rows' own scatter)."""
    from compositor.splash import load_material

    mine = [r for r in rows if r["material"] == name]
    n = _column(mine, "droplets")
    w = _column(mine, "weight")
    e = _expected_droplets(
        load_material(name), _column(mine, "alpha_deg"), _column(mine, "impact_speed_m_s"), mu_scale
    )
    return np.sum(w * n) / np.sum(w * e), np.sqrt(np.sum((w * (n - e)) ** 2)) / np.sum(w * e)


@pytest.mark.parametrize("name", ["wood", "plastic"])
def test_splash_file_droplets_match_the_model_expectation(exported, name):
    ratio, se = _weighted_count_ratio(exported["rows"], name, 1.0)
    assert se < 0.01, se  # the check below resolves a 5 % error
    assert abs(ratio - 1.0) < 0.025, (ratio, se)


@pytest.mark.parametrize("name", ["wood", "plastic"])
def test_the_droplet_check_fails_for_mu_n_off_by_5_percent(exported, name):
    ratio, _ = _weighted_count_ratio(exported["rows"], name, 1.05)
    assert abs(ratio - 1.0) > 0.025, ratio


def test_splash_rows_are_impacts_on_the_ground(exported, split_ground):
    rows = exported["rows"]
    frames = _column(rows, "frame", int)
    assert set(frames) == set(range(1, N_FRAMES + 1))
    alpha = _column(rows, "alpha_deg")
    assert np.all(alpha < 0.5)  # a level plane, no wind: head-on impacts
    assert {r["crown"] for r in rows} <= {"0", "1"}
    # impact points project into the image on the matching material's half
    intr = Intrinsics.from_fov(W, H, 60.0)
    p = np.stack([_column(rows, c) for c in ("x", "y", "z")], axis=1)
    xy = intr.project(p)
    left = xy[:, 0] < W / 2
    material = np.array([r["material"] for r in rows])
    assert np.mean((material == "wood") == left) > 0.99  # rows on the boundary pixel column may differ


def test_particles_per_event_agree_with_the_splash_file(exported):
    rows = exported["rows"]
    out = exported["dir"]
    seen: dict[int, set] = {}
    for k in range(1, N_FRAMES + 1):
        cols, comments = read_ply(out / f"p.{k:04d}.ply")
        assert "material 1 wood" in comments and "material 2 plastic" in comments
        for e, i in zip(cols["event"].astype(np.int64).tolist(), cols["id"].tolist(), strict=True):
            seen.setdefault(e, set()).add(i)
    # the splashes of frames 1-2 have landed before the last exported frame (their flight
    # is shorter than the 4 frames left), so every one of their droplets was exported
    early = [r for r in rows if int(r["frame"]) <= 2]
    assert len(early) > 100
    got = np.array([len(seen.get(int(r["event"]), ())) for r in early])
    want = _column(early, "droplets", int)
    np.testing.assert_array_equal(got, want)


def test_a_chunk_writes_its_own_frames_and_a_single_file_is_refused(split_ground, tmp_path):
    out = tmp_path / "rain.####.png"
    rainify(*_args(split_ground, out, "--frames", "1-2", "--export-particles", tmp_path / "p.####.csv"))
    assert sorted(p.name for p in tmp_path.glob("p.*.csv")) == ["p.0001.csv", "p.0002.csv"]
    first = (tmp_path / "p.0001.csv").read_bytes()
    rainify(*_args(split_ground, out, "--frames", "3", "--export-particles", tmp_path / "p.####.csv"))
    assert (tmp_path / "p.0001.csv").read_bytes() == first  # another chunk leaves it alone
    proc = rainify(
        *_args(
            split_ground,
            tmp_path / "b.####.png",
            "--frames",
            "1-3",
            "--export-particles",
            tmp_path / "all.usd",
        ),
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "--export-particles" in proc.stderr and "per-frame pattern" in proc.stderr
    assert not (tmp_path / "all.usd").exists() and not list(tmp_path.glob("b.*.png"))
    # a resumed run (frames 1-3 done) of the whole shot is refused the same way
    proc = rainify(*_args(split_ground, out, "--export-splashes", tmp_path / "s.csv"), check=False)
    assert proc.returncode == 2 and "--export-splashes" in proc.stderr and "resumed" in proc.stderr
    assert not (tmp_path / "s.csv").exists()


def test_a_whole_shot_usd_export(split_ground, tmp_path):
    from pxr import Usd, UsdGeom

    rainify(*_args(split_ground, tmp_path / "rain.####.png", "--export-particles", tmp_path / "shot.usd",
                   "--particle-frame", "world"))  # fmt: skip
    stage = Usd.Stage.Open(str(tmp_path / "shot.usd"))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1, N_FRAMES)
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    points = UsdGeom.Points(stage.GetPrimAtPath("/rainify/splash_droplets"))
    p = np.array(points.GetPointsAttr().Get(4))
    assert p.shape[0] > 1000
    # world frame: y is up, the ground is 4 m below the camera; droplets fly above it
    assert np.all(p[:, 1] > -CAMERA_HEIGHT_M - 0.01) and np.median(p[:, 1]) < -CAMERA_HEIGHT_M + 0.05


@pytest.mark.parametrize(
    ("flag", "path", "message"),
    [
        ("--export-particles", "flat.ply", "per-frame pattern"),
        ("--export-particles", "p.abc", "unknown file type '.abc'"),
        ("--export-splashes", "s.ply", "unknown file type '.ply'"),
    ],
)
def test_bad_export_paths(split_ground, tmp_path, flag, path, message):
    proc = rainify(*_args(split_ground, tmp_path / "o.####.png", flag, tmp_path / path), check=False)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and message in proc.stderr
    assert flag in proc.stderr and not list(tmp_path.iterdir())


def test_bad_particle_frame_and_splash_lod(split_ground, tmp_path):
    proc = rainify(*_args(split_ground, tmp_path / "o.####.png", "--particle-frame", "up"), check=False)
    assert proc.returncode == 2 and "--particle-frame" in proc.stderr
    proc = rainify(*_args(split_ground, tmp_path / "o.####.png", "--splash-lod", "maybe"), check=False)
    assert proc.returncode == 2 and "--splash-lod" in proc.stderr
    assert not list(tmp_path.iterdir())


def test_a_resumed_job_exports_every_frame_of_a_pattern(split_ground, tmp_path):
    out = tmp_path / "rain.####.png"
    rainify(*_args(split_ground, out, "--frames", "1-2"))  # frames 1-2 rendered, no export
    rainify(*_args(split_ground, out, "--export-splashes", tmp_path / "s.####.csv"))
    # the frames done without the export are rendered again for it; none is missing
    assert sorted(p.name for p in tmp_path.glob("s.*.csv")) == [
        f"s.{k:04d}.csv" for k in range(1, N_FRAMES + 1)
    ]
    before = {p.name: p.read_bytes() for p in tmp_path.glob("s.*.csv")}
    proc = rainify(*_args(split_ground, out, "--export-splashes", tmp_path / "s.####.csv"))
    assert "already done" in proc.stderr  # a finished job skips every frame ...
    assert {p.name: p.read_bytes() for p in tmp_path.glob("s.*.csv")} == before  # ... and its exports


def test_splash_lod_off_exports_every_splash_with_weight_one_through_the_cli(split_ground, tmp_path):
    # every splash of a 4 m high view of 40 m of ground is millions of droplets: a drizzle
    rainify(
        *_args(split_ground, tmp_path / "o.####.png", "--frames", "1", "--splash-lod", "off",
               "--export-splashes", tmp_path / "s.####.csv", rate="0.3")
    )  # fmt: skip
    with open(tmp_path / "s.0001.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) > 100 and {r["weight"] for r in rows} == {"1"}, len(rows)


# The whole-shot USD export once hung for good in CI: usd-core's libraries, loaded while the
# kernel loader thread imported scipy.linalg, each waited for what the other held (see
# compositor/_usd.py). The script runs the rainify command in a process whose kernel loader is
# made to take 2 s (so that it is certainly running when the export opens) and records, when
# ``pxr`` is first imported, whether the loader thread is still alive.
_WATCH_PXR = """
import sys, threading, time
import compositor._numba as nb
nb.load_cached_kernels = lambda kernels=None: time.sleep(2.0)
if {skip_wait}:
    nb.finish_loading_kernels = lambda: None
seen = []
def hook(event, args):
    if event == "import" and args[0] == "pxr" and not seen:
        seen.append(any(t.name == "rainify-kernels" and t.is_alive() for t in threading.enumerate()))
sys.addaudithook(hook)
from compositor.cli import main
status = main(sys.argv[1:])
print("loader alive at pxr import:", seen, "status:", status)
"""


@pytest.mark.parametrize("skip_wait", [False, True], ids=["rainify", "companion-no-wait"])
def test_usd_is_imported_only_after_the_kernel_loader_finished(split_ground, tmp_path, skip_wait):
    args = _args(split_ground, tmp_path / "r.####.png", "--export-particles", tmp_path / "shot.usda")
    proc = subprocess.run(
        [sys.executable, "-c", _WATCH_PXR.format(skip_wait=skip_wait), *map(str, args)],
        capture_output=True, text=True, timeout=300, cwd=REPO,
    )  # fmt: skip
    assert "status: 0" in proc.stdout, proc.stderr
    # the companion (no wait) imports pxr beside the running loader: the hazard the test sees
    expected = "[True]" if skip_wait else "[False]"
    assert f"loader alive at pxr import: {expected}" in proc.stdout, proc.stdout
