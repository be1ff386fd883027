"""Particle export: CSV and binary PLY point caches with the documented columns."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest
from impacts_helpers import patch_geometry

from compositor.errors import SettingsError
from compositor.impacts import SplashSimulator, read_ply, write_particles, write_particles_csv
from compositor.impacts._export import CSV_COLUMNS, frame_path
from compositor.splash import load_material

FPS = 24.0
REQUIRED = ("frame", "event", "droplet", "material", "x", "y", "z", "vx", "vy", "vz", "radius_m")


@pytest.fixture(scope="module")
def tables():
    wood = load_material("wood")
    geometry, _ = patch_geometry(materials={0: wood})
    sim = SplashSimulator(geometry, 20.0, FPS, 0.5 / FPS, seed=4)
    return [sim.droplets_for_exposure(k)[1] for k in (7, 8)]


def test_csv_has_the_required_columns_and_round_trips(tmp_path, tables):
    path = tmp_path / "particles.csv"
    write_particles_csv(path, tables)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert set(REQUIRED) <= set(rows[0]) and tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == sum(len(t) for t in tables)
    first = tables[0]
    r = rows[0]
    assert int(r["frame"]) == 7 and int(r["event"]) == first.event[0] and r["material"] == "wood"
    np.testing.assert_allclose([float(r[c]) for c in ("x", "y", "z")], first.position_cam_m[0], rtol=1e-8)
    np.testing.assert_allclose([float(r[c]) for c in ("vx", "vy", "vz")], first.velocity_m_s[0], rtol=1e-8)
    assert float(r["radius_m"]) == pytest.approx(first.radius_m[0], rel=1e-8)
    assert [p for p in os.listdir(tmp_path) if p.startswith(".tmp")] == []


def test_ply_per_frame_is_binary_little_endian_and_round_trips(tmp_path, tables):
    written = write_particles(tmp_path / "splash.####.ply", tables)
    assert [os.path.basename(p) for p in written] == ["splash.0007.ply", "splash.0008.ply"]
    with open(written[0], "rb") as fh:
        head = fh.read(200)
    assert head.startswith(b"ply\nformat binary_little_endian 1.0\n")
    cols, comments = read_ply(written[0])
    t = tables[0]
    assert {"x", "y", "z", "vx", "vy", "vz", "radius_m", "frame", "event", "droplet", "material_id"} <= set(
        cols
    )
    np.testing.assert_allclose(np.stack([cols["x"], cols["y"], cols["z"]], 1), t.position_cam_m, rtol=1e-6)
    np.testing.assert_array_equal(cols["event"].astype(np.int64), t.event)
    np.testing.assert_array_equal(cols["frame"], 7)
    assert "material 0 wood" in comments


def test_particle_paths_and_formats(tmp_path, tables):
    assert frame_path("a.%04d.ply", 12) == "a.0012.ply"
    assert frame_path("a.{frame:05d}.ply", 12) == "a.00012.ply"
    with pytest.raises(SettingsError, match="frame number"):
        write_particles(tmp_path / "flat.ply", tables)
    with pytest.raises(SettingsError, match="format"):
        write_particles(tmp_path / "p.abc", tables)
    assert not list(tmp_path.iterdir())


def test_export_is_before_level_of_detail(tables):
    wood = load_material("wood")
    geometry, _ = patch_geometry(materials={0: wood})
    sim = SplashSimulator(geometry, 20.0, FPS, 0.5 / FPS, seed=4)
    batch, table = sim.droplets_for_exposure(7)
    imp = sim.impacts_for_frame(7)
    born = table.birth_frame == 7
    # every impact of the frame with droplets is in the table, thinned or not
    assert np.all(np.isin(np.unique(table.event[born]), imp.event))
    assert len(np.unique(table.event[born])) > 0.9 * len(imp)
    assert np.any(batch.weight > 1.0)  # the drawn pass is thinned ...
    assert len(table) > len(batch)  # ... the export is not


def test_drawn_droplets_do_not_depend_on_the_export_and_tables_are_lazy():
    wood = load_material("wood")
    geometry, _ = patch_geometry(materials={0: wood})
    on = SplashSimulator(geometry, 20.0, FPS, 0.5 / FPS, seed=4, export_particles=True)
    off = SplashSimulator(geometry, 20.0, FPS, 0.5 / FPS, seed=4, export_particles=False)
    b_on, deferred = on.droplets_for_exposure(9)
    assert not on._thinned_cache  # nothing thinned was simulated for drawing
    b_off, empty = off.droplets_for_exposure(9)
    np.testing.assert_array_equal(b_on.positions_cam_m, b_off.positions_cam_m)
    np.testing.assert_array_equal(b_on.weight, b_off.weight)
    assert len(empty) == 0
    eager = SplashSimulator(geometry, 20.0, FPS, 0.5 / FPS, seed=4).particle_table(9)
    assert len(deferred) == len(eager) > 0
    np.testing.assert_array_equal(deferred.event, eager.event)
    np.testing.assert_array_equal(deferred.position_cam_m, eager.position_cam_m)
