"""Particle and splash-event export (issue 18): the render's own droplets, stable ids, formats."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest
from impacts_helpers import patch_geometry

from compositor.errors import SettingsError
from compositor.impacts import (
    ExportSink,
    SplashSimulator,
    read_ply,
    splash_event_table,
    world_rotation,
)
from compositor.impacts._export import (
    CSV_DECIMALS,
    PARTICLE_COLUMNS,
    SPLASH_COLUMNS,
    check_export_path,
    csv_bytes,
    id_period_frames,
)
from compositor.splash import load_material

FPS = 24.0
FRAMES = (7, 8)


@pytest.fixture(scope="module")
def scene():
    wood = load_material("wood")
    geometry, _ = patch_geometry(materials={0: wood})
    return geometry


def _sim(geometry, **kw):
    return SplashSimulator(geometry, 20.0, FPS, 0.5 / FPS, seed=4, **kw)


@pytest.fixture(scope="module")
def tables(scene):
    sim = _sim(scene)
    return [sim.droplets_for_exposure(k)[1] for k in FRAMES]


# --------------------------------------------------------------------------- the render's own data
def test_export_holds_only_the_drawn_splashes_with_their_weights(scene):
    sim = _sim(scene)
    batch, table = sim.droplets_for_exposure(7)
    assert len(table) > 0
    for f in np.unique(table.birth_frame):
        imp = sim.impacts_for_frame(int(f))
        weight = sim._event_weights(imp)
        rows = table.birth_frame == f
        index = np.searchsorted(imp.event, table.event[rows])
        np.testing.assert_array_equal(imp.event[index], table.event[rows])
        # every exported droplet belongs to a kept splash and carries that splash's 1/p
        assert np.all(weight[index] > 0)
        np.testing.assert_array_equal(table.weight[rows], weight[index])
    assert np.any(table.weight > 1.0)  # this scene is thinned: weights 1/p > 1
    # the droplets drawn at the first sub-frame are among the exported ones: (radius, weight) pairs
    drawn = np.isfinite(batch.positions_cam_m[0, :, 0])
    pairs = set(zip(batch.radius_m[drawn].tolist(), batch.weight[drawn].tolist(), strict=True))
    exported = set(
        zip(
            table.radius_m.astype(np.float32).tolist(),
            table.weight.astype(np.float32).tolist(),
            strict=True,
        )
    )
    assert drawn.sum() > 0 and pairs <= exported


def test_splash_lod_off_exports_every_splash_with_weight_one(scene):
    from compositor.impacts import SplashSettings

    sim = _sim(scene, settings=SplashSettings(lod=False))
    _, table = sim.droplets_for_exposure(7)
    np.testing.assert_array_equal(table.weight, 1.0)
    events = splash_event_table(sim, 7)
    assert len(events) == len(sim.impacts_for_frame(7)) > 0  # nothing thinned
    lod_on = splash_event_table(_sim(scene), 7)
    assert len(lod_on) < len(events)


def test_ids_are_stable_over_frames_and_chunks_and_unique_in_a_frame(scene, tables):
    a, b = tables
    for t in tables:
        assert len(np.unique(t.id)) == len(t)
        assert t.id.min() >= 0 and t.id.max() < 2**31
    key_a = {(e, d): i for e, d, i in zip(a.event.tolist(), a.droplet.tolist(), a.id.tolist(), strict=True)}
    common = [
        (key_a[(e, d)], i)
        for e, d, i in zip(b.event.tolist(), b.droplet.tolist(), b.id.tolist(), strict=True)
        if (e, d) in key_a
    ]
    assert len(common) > 0.5 * len(b)
    assert all(x == y for x, y in common)
    # a farm chunk that starts at frame 8 gives the same ids
    alone = _sim(scene).droplets_for_exposure(8)[1]
    np.testing.assert_array_equal(alone.id, b.id)
    np.testing.assert_array_equal(alone.event, b.event)


def test_particle_droplets_per_event_agree_with_the_splash_file(scene):
    sim = _sim(scene)
    k = 7
    events = splash_event_table(sim, k)
    assert len(events) > 0
    # every droplet of a splash lives in some frame's interval: the union over the frames of
    # its flight holds each droplet exactly once per id
    seen: dict[int, set] = {}
    last = k + int(np.ceil(sim.settings.max_droplet_age_s * FPS)) + 1
    for f in range(k, last + 1):
        t = sim.particle_table(f)
        born = t.birth_frame == k
        for e, i in zip(t.event[born].tolist(), t.id[born].tolist(), strict=True):
            seen.setdefault(e, set()).add(i)
    counts = np.array([len(seen.get(int(e), ())) for e in events.event])
    np.testing.assert_array_equal(counts, events.droplets)


def test_world_frame_is_up_aligned_and_right_handed(scene):
    r = world_rotation(scene.up_cam)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(r @ scene.up_cam, [0.0, 1.0, 0.0], atol=1e-12)
    # the camera's forward axis points along -z (and down, the camera is pitched 40 deg)
    fwd = r @ np.array([0.0, 0.0, 1.0])
    assert fwd[2] < 0 and fwd[1] < 0 and abs(fwd[0]) < 1e-12
    # impacts on the level ground plane 1.5 m below the camera all have world y = -1.5
    from compositor.impacts._export import splash_columns

    ev = splash_event_table(_sim(scene), 7)
    cols = splash_columns(ev, "world", r)
    np.testing.assert_allclose(cols["y"], -1.5, atol=2e-3)  # the depth map is float32 (~1e-7 rel)
    normals = np.stack([cols["nx"], cols["ny"], cols["nz"]], 1)
    np.testing.assert_allclose(normals, np.broadcast_to([0.0, 1.0, 0.0], normals.shape), atol=1e-3)


# --------------------------------------------------------------------------- the writers
def test_csv_formatter_matches_python_formatting():
    rng = np.random.default_rng(0)
    ints = np.concatenate([rng.integers(-(10**12), 10**12, 500), [0, -1, 1, 10, -10, 2**31 - 1]])
    floats = np.concatenate(
        [rng.normal(0, 30, 500) * 10.0 ** rng.integers(-9, 3, 500), [0.0, -0.0, 1.0, -1e-9]]
    )
    n = min(len(ints), len(floats))
    cols = {"frame": ints[:n], "x": floats[:n], "pscale": np.abs(floats[:n]), "material": np.zeros(n, int)}
    text = csv_bytes(cols, ("frame", "x", "pscale", "material"), {0: 'a,"b'}).decode()
    rows = list(csv.reader(text.splitlines()))
    assert len(rows) == n
    for row, i, x, p in zip(rows, ints[:n], floats[:n], np.abs(floats[:n]), strict=True):
        assert int(row[0]) == i
        # fixed decimals: within half a unit of the last decimal (+ float64 rounding of x * 10^d)
        assert abs(float(row[1]) - x) <= 0.5 * 10.0 ** -CSV_DECIMALS["x"] * (1 + 1e-9) + 1e-15 * abs(x)
        assert abs(float(row[2]) - p) <= 0.5 * 10.0 ** -CSV_DECIMALS["pscale"] * (1 + 1e-9) + 1e-15 * p
        assert row[3] == 'a,"b'
    with pytest.raises(ValueError, match="non-finite"):
        csv_bytes({"x": np.array([np.nan])}, ("x",), {})


def test_csv_per_frame_and_single_file_round_trip(tmp_path, tables):
    single = ExportSink(str(tmp_path / "all.csv"), "particles")
    per_frame = ExportSink(str(tmp_path / "p.####.csv"), "particles")
    for t in tables:
        single.write(t)
        per_frame.write(t)
        assert os.path.exists(tmp_path / f"p.{t.frame:04d}.csv")  # written as soon as it comes
    assert not (tmp_path / "all.csv").exists()  # the single file appears only when complete
    single.close()
    per_frame.close()
    with open(tmp_path / "all.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == PARTICLE_COLUMNS
    assert len(rows) == sum(len(t) for t in tables)
    t = tables[0]
    got = np.array([[float(r[c]) for c in ("x", "y", "z", "vx", "vy", "vz")] for r in rows[: len(t)]])
    want = np.concatenate([t.position_cam_m, t.velocity_m_s], axis=1)
    np.testing.assert_allclose(got, want, atol=0.5e-6 + 1e-12)  # 6 decimals
    np.testing.assert_array_equal([int(r["id"]) for r in rows[: len(t)]], t.id)
    np.testing.assert_array_equal([int(r["event"]) for r in rows[: len(t)]], t.event)
    assert {r["material"] for r in rows} == {"wood"}
    with open(tmp_path / "p.0008.csv", newline="") as fh:
        assert sum(1 for _ in csv.DictReader(fh)) == len(tables[1])
    assert [p for p in os.listdir(tmp_path) if p.startswith(".")] == []


def test_aborted_single_file_leaves_nothing(tmp_path, tables):
    sink = ExportSink(str(tmp_path / "all.csv"), "particles")
    sink.write(tables[0])
    sink.abort()
    usd = ExportSink(str(tmp_path / "all.usd"), "particles")
    usd.write(tables[0])
    usd.abort()
    assert os.listdir(tmp_path) == []


def test_ply_has_houdini_attributes_and_round_trips(tmp_path, tables, scene):
    sink = ExportSink(
        str(tmp_path / "splash.####.ply"), "particles", frame_space="world", up_cam=scene.up_cam
    )
    for t in tables:
        sink.write(t)
    sink.close()
    assert [os.path.basename(p) for p in sink.written] == ["splash.0007.ply", "splash.0008.ply"]
    with open(sink.written[0], "rb") as fh:
        assert fh.read(40).startswith(b"ply\nformat binary_little_endian 1.0\n")
    cols, comments = read_ply(sink.written[0])
    assert {"x", "y", "z", "vx", "vy", "vz", "pscale", "id", "age", "life", "weight", "material_id"} <= set(
        cols
    )
    t = tables[0]
    r = world_rotation(scene.up_cam)
    np.testing.assert_allclose(
        np.stack([cols["x"], cols["y"], cols["z"]], 1), t.position_cam_m @ r.T, rtol=1e-6
    )
    np.testing.assert_array_equal(cols["id"], t.id)
    np.testing.assert_allclose(cols["weight"], t.weight, rtol=1e-6)
    np.testing.assert_allclose(cols["pscale"], t.radius_m, rtol=1e-6)
    assert np.all(cols["age"] >= 0) and np.all(cols["age"] < cols["life"])
    assert "material 0 wood" in comments and any(c.startswith("frame world") for c in comments)


def test_usd_points_read_back_with_pxr(tmp_path, tables):
    from pxr import Usd, UsdGeom

    sink = ExportSink(str(tmp_path / "shot.usdc"), "particles", fps=FPS)
    for t in tables:
        sink.write(t)
    sink.close()
    stage = Usd.Stage.Open(str(tmp_path / "shot.usdc"))
    assert stage.GetTimeCodesPerSecond() == FPS
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == FRAMES
    points = UsdGeom.Points(stage.GetPrimAtPath("/rainify/splash_droplets"))
    api = UsdGeom.PrimvarsAPI(points.GetPrim())
    for t in tables:
        k = t.frame
        np.testing.assert_allclose(np.array(points.GetPointsAttr().Get(k)), t.position_cam_m, rtol=1e-6)
        np.testing.assert_allclose(np.array(points.GetVelocitiesAttr().Get(k)), t.velocity_m_s, rtol=1e-6)
        np.testing.assert_array_equal(np.array(points.GetIdsAttr().Get(k)), t.id)
        np.testing.assert_allclose(np.array(points.GetWidthsAttr().Get(k)), 2 * t.radius_m, rtol=1e-6)
        np.testing.assert_allclose(np.array(api.GetPrimvar("weight").Get(k)), t.weight, rtol=1e-6)


def test_splash_file_columns(tmp_path, scene):
    sim = _sim(scene)
    sink = ExportSink(str(tmp_path / "s.csv"), "splashes")
    tables = [splash_event_table(sim, k) for k in FRAMES]
    for t in tables:
        sink.write(t)
    sink.close()
    with open(tmp_path / "s.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == SPLASH_COLUMNS
    assert len(rows) == sum(len(t) for t in tables) > 0
    np.testing.assert_array_equal([int(r["droplets"]) for r in rows[: len(tables[0])]], tables[0].droplets)
    np.testing.assert_array_equal(
        [int(r["frame"]) for r in rows], np.repeat(FRAMES, [len(t) for t in tables])
    )


def test_bad_export_paths_are_refused(tmp_path):
    with pytest.raises(SettingsError, match="per-frame pattern"):
        check_export_path("flat.ply", "--export-particles")
    with pytest.raises(SettingsError, match="unknown file type '.abc'"):
        check_export_path("p.abc", "--export-particles")
    with pytest.raises(SettingsError, match="whole shot"):
        check_export_path("p.####.usd", "--export-particles")
    with pytest.raises(SettingsError, match="--export-splashes"):
        check_export_path("s.ply", "--export-splashes")
    assert not list(tmp_path.iterdir())


def test_id_period_covers_a_droplet_lifetime(scene):
    sim = _sim(scene)
    period = id_period_frames(sim)
    assert period & (period - 1) == 0
    assert period > sim.settings.max_droplet_age_s * FPS + 2


def test_exporting_a_1080p_frame_costs_less_than_simulating_it(tmp_path):
    """Issue 18: one 1080p frame at 25 mm/h exports in less time and memory than the render.

    Held against the splash simulation alone (the render's CPU half; the GL half comes on top),
    on the second frame of a render (the first one also simulates a droplet lifetime of birth
    frames), with the pipeline's level-of-detail settings. Measured on the development machine:
    the street at 1080p, ~190k rows, table + PLY ~0.3 s against ~0.9 s of simulation and streaks.
    """
    import time
    import tracemalloc

    from impacts_helpers import plane_geometry

    from compositor.impacts import SplashSettings
    from compositor.pipeline import SPLASH_LOD_MIN_RADIUS_PX, splash_budget

    wood = load_material("wood")
    geometry, _ = plane_geometry(width=1920, height=1080, pitch_deg=20.0, far_m=40.0, materials={0: wood})
    settings = SplashSettings(
        lod_min_radius_px=SPLASH_LOD_MIN_RADIUS_PX, max_splashes_per_frame=splash_budget(geometry.intrinsics)
    )
    sim = SplashSimulator(geometry, 25.0, 25.0, 0.5 / 25.0, seed=1, settings=settings, export_particles=False)
    sim.droplets_for_exposure(10)
    sink = ExportSink(str(tmp_path / "p.####.ply"), "particles")  # opened once per job
    tracemalloc.start()
    t0 = time.perf_counter()
    sim.droplets_for_exposure(11)
    t_sim = time.perf_counter() - t0
    peak_sim = tracemalloc.get_traced_memory()[1]
    tracemalloc.reset_peak()
    t0 = time.perf_counter()
    table = sim.particle_table(11)
    sink.write(table)
    t_export = time.perf_counter() - t0
    peak_export = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(table) > 50_000
    assert t_export < t_sim, (t_export, t_sim)
    assert peak_export < peak_sim, (peak_export, peak_sim)


def test_world_velocities_of_a_droplet_over_two_frames_show_gravity_along_minus_y(scene, tables):
    """Physical invariant: without drag a droplet's velocity changes by (0, -g dt, 0) in the
    up-aligned world frame between its states in two frames (the same id)."""
    from compositor.impacts._export import particle_columns

    r = world_rotation(scene.up_cam)
    a, b = (particle_columns(t, "world", r) for t in tables)
    index_a = {i: n for n, i in enumerate(a["id"].tolist())}
    pairs = [(index_a[i], n) for n, i in enumerate(b["id"].tolist()) if i in index_a]
    ia, ib = np.array(pairs).T
    dt = b["time_s"][ib] - a["time_s"][ia]
    assert ia.size > 100 and np.all(dt > 0)
    dv = np.stack([b[c][ib] - a[c][ia] for c in ("vx", "vy", "vz")], axis=1)
    # g = 9.81 m/s^2 (docs/design.md §3). 1e-6 m/s: float64 states through a 3x3 rotation; a g off by
    # 1 % would be ~4e-3 m/s over one 1/24 s frame
    np.testing.assert_allclose(dv, np.stack([0 * dt, -9.81 * dt, 0 * dt], axis=1), atol=1e-6)
