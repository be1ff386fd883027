"""What the splash stage holds in memory for a whole render (issue 17: peak RSS at 1080p).

The scene geometry and the rain impact field live as long as the render: per pixel they may
hold the depth, area and labels (12 B), the landing search's table with the normals in it
(20 B), and the field's tile tables (12 B per pixel with rain); not the points (12 B, computed
from the depth on request), nor a second copy of the normals (12 B), nor the float64 rate map
(8 B, recomputed on request). The droplet deposition reads a float32 occlusion depth as it is,
without a float64 copy; the birth cache keeps the impacts whose splashes or crowns are drawn.
Each bound has a companion that shows it catches the old layout.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from impacts_helpers import plane_geometry, simple_material
from test_exposure_kernel import _pole_scene

from compositor.gl import _paths
from compositor.gl.targets import occlusion_depth
from compositor.impacts import SplashSettings, SplashSimulator, _ballistics
from compositor.impacts._impacts import RainImpactField
from compositor.scene.geometry import backproject, normals_and_areas
from compositor.splash import load_material

FPS = 24.0

#: What the geometry and the impact field may hold per pixel [B]: depth 4 + area 4 + labels 4
#: + the landing table (n_x, n_y, n_z, n . P, depth) 20, the normals a view of it (the
#: geometry) + the field's per-pixel CDF 8 and pixel index 4 = 44, with 4 B of room for the
#: per-tile tables and the small arrays. The old layout held 32 B more (points 12, normals
#: apart from the table 12, rate map 8): 76 B.
HELD_BYTES_PER_PIXEL = 48.0


def _held_array_bytes(*roots) -> int:
    """Bytes of the numpy buffers reachable from ``roots`` through attributes, dicts, lists and
    tuples (each buffer once, views counted as their base)."""
    seen_obj: set[int] = set()
    seen_buf: set[int] = set()
    total = 0
    stack = list(roots)
    while stack:
        obj = stack.pop()
        if id(obj) in seen_obj:
            continue
        seen_obj.add(id(obj))
        if isinstance(obj, np.ndarray):
            base = obj
            while isinstance(base.base, np.ndarray):
                base = base.base
            if id(base) not in seen_buf:
                seen_buf.add(id(base))
                total += base.nbytes
            continue
        if isinstance(obj, dict):
            stack.extend(obj.values())
        elif isinstance(obj, list | tuple | set | frozenset):
            stack.extend(obj)
        elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("compositor"):
            stack.extend(vars(obj).values())
        elif hasattr(type(obj), "__dataclass_fields__"):
            stack.extend(getattr(obj, f) for f in type(obj).__dataclass_fields__)
    return total


def _field(width=320, height=180):
    materials = {0: simple_material("m", 20.0, 5.0)}
    geometry, _ = plane_geometry(width=width, height=height, materials=materials, far_m=200.0)
    return geometry, RainImpactField(geometry, 25.0, FPS, np.zeros(3), 7, {0})


def test_the_geometry_and_the_impact_field_hold_at_most_48_bytes_per_pixel():
    geometry, field = _field()
    pixels = geometry.depth_m.size
    assert np.isfinite(geometry.depth_m).mean() > 0.9  # rain on nearly every pixel
    # the landing search's table is the geometry's own (no other table is built)
    assert _ballistics._surface_table(geometry) is geometry.surface_table
    held = _held_array_bytes(field)
    assert held / pixels <= HELD_BYTES_PER_PIXEL, held / pixels
    # what it no longer holds is still there on request, the same floats
    points = backproject(geometry.depth_m, geometry.intrinsics)
    assert np.array_equal(geometry.points_cam_m, points, equal_nan=True)
    normals, _ = normals_and_areas(points, geometry.depth_m)
    assert np.array_equal(geometry.normals_cam, normals, equal_nan=True)
    assert np.shares_memory(geometry.normals_cam, geometry.surface_table)
    assert field.rate_per_s.shape == geometry.depth_m.shape
    assert field.total_rate_per_s() == float(field.rate_per_s.sum())


def test_the_old_layout_exceeds_the_bound():
    # the companion: the geometry keeping its points and its own normals, and the field its rate
    # map, as before
    geometry, field = _field()
    kept = {
        "points_cam_m": geometry.points_cam_m,
        "normals_cam": np.ascontiguousarray(geometry.normals_cam),
        "rate_per_s": field.rate_per_s,
    }
    held = _held_array_bytes(field, kept)
    assert held / geometry.depth_m.size > HELD_BYTES_PER_PIXEL, held / geometry.depth_m.size


def test_points_at_are_the_rows_of_the_backprojected_points():
    geometry = _pole_scene()
    full = backproject(geometry.depth_m, geometry.intrinsics).reshape(-1, 3)
    flat = np.random.default_rng(5).integers(0, full.shape[0], 500)
    got = geometry.points_at(flat)
    assert got.dtype == np.float32
    assert np.array_equal(got, full[flat], equal_nan=True)  # bit for bit, NaN where no depth
    assert np.array_equal(geometry.points_at(np.arange(full.shape[0])), full, equal_nan=True)


def _exposure_batch():
    sim = SplashSimulator(_pole_scene(), 50.0, FPS, 0.5 / FPS, seed=3, settings=SplashSettings())
    return sim, sim.droplets_for_exposure(6)[0]


def _deposit(batch, k, scene_z):
    return _paths.deposit_paths(
        batch.positions_cam_m, batch.radius_m, batch.weight, k.fx, k.fy, k.cx, k.cy, scene_z,
        splash_id=batch.scatter_keys(),
    )  # fmt: skip


def test_a_float32_depth_deposits_what_its_float64_copy_deposits():
    # the kernels compare the depth with float64 depths: float32 promotes exactly, so every
    # decision (occlusion, placement on the surface) and every sum is the same
    sim, batch = _exposure_batch()
    scene_z = occlusion_depth(sim.geometry.depth_m)
    assert scene_z.dtype == np.float32 and len(batch) > 100
    k = sim.geometry.intrinsics
    (s32, e32, r32, w32), en32 = _deposit(batch, k, scene_z)
    (s64, e64, r64, w64), en64 = _deposit(batch, k, scene_z.astype(np.float64))
    assert en32.any()
    for a, b in ((s32, s64), (e32, e64), (r32, r64), (w32, w64), (en32, en64)):
        assert np.array_equal(a, b)


def _deposit_peak_bytes_per_pixel(batch, k, scene_z) -> float:
    _deposit(batch, k, scene_z)  # compiled and warm before measuring
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        before = tracemalloc.get_traced_memory()[0]
        _deposit(batch, k, scene_z)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return (peak - before) / scene_z.size


#: The deposition's peak above what it is given [B per pixel]: two float64 energy maps (one per
#: thread, 16) and the float32 result (4) = 20, with 2 B of room for the segments of this batch.
#: The old float64 copy of the depth added 8 B: 28 B.
DEPOSIT_PEAK_BYTES_PER_PIXEL = 22.0


def _big_depth(sim):
    # a 640x480 occlusion depth (the batch's droplets fall in its top-left corner), so that the
    # per-pixel maps outweigh the per-droplet arrays
    z = np.full((480, 640), np.float32(1e6), np.float32)
    small = occlusion_depth(sim.geometry.depth_m)
    z[: small.shape[0], : small.shape[1]] = small
    return z


def test_the_deposition_peaks_at_22_bytes_per_pixel_of_a_float32_depth():
    sim, batch = _exposure_batch()
    per_px = _deposit_peak_bytes_per_pixel(batch, sim.geometry.intrinsics, _big_depth(sim))
    assert per_px <= DEPOSIT_PEAK_BYTES_PER_PIXEL, per_px


def test_a_float64_copy_of_the_depth_exceeds_the_deposition_bound(monkeypatch):
    # the companion: the old layout, the depth copied to float64 for the kernels
    sim, batch = _exposure_batch()
    monkeypatch.setattr(_paths, "_kernel_depth", lambda z: np.ascontiguousarray(z, np.float64))
    per_px = _deposit_peak_bytes_per_pixel(batch, sim.geometry.intrinsics, _big_depth(sim))
    assert per_px > DEPOSIT_PEAK_BYTES_PER_PIXEL, per_px


@pytest.mark.parametrize("dtype", [np.float64, np.int64])
def test_other_depths_are_read_as_float64(dtype):
    z = np.arange(12, dtype=dtype).reshape(3, 4)
    got = _paths._kernel_depth(z)
    assert got.dtype == np.float64 and np.array_equal(got, z)


def _budgeted_simulator(fov_deg: float, budget: int):
    # a ground plane of brick with a tight splash budget: most impacts are thinned (their
    # splashes never sampled), as at 1080p, where the budget draws ~100 of a frame's ~15,000
    geometry, _ = plane_geometry(
        width=320, height=240, fov_deg=fov_deg, materials={0: load_material("brick")}, far_m=60.0
    )
    settings = SplashSettings(max_splashes_per_frame=budget)
    return SplashSimulator(geometry, 50.0, FPS, 0.5 / FPS, seed=11, settings=settings)


#: What the birth cache may hold per drawn droplet [B]: origin and velocity (48), radius, birth
#: time and landing age (24), its impact's index and its number (12) = 84, with 12 B of room;
#: and per kept impact 256 B (its columns are ~150 B). The old layout kept every impact of the
#: frame, thinned or not (~150 B each).
BORN_BYTES_PER_DROPLET = 96.0
BORN_BYTES_PER_KEPT_IMPACT = 256.0


def _born_bound(born) -> float:
    return BORN_BYTES_PER_DROPLET * len(born.droplet) + BORN_BYTES_PER_KEPT_IMPACT * len(born.impacts)


def test_the_birth_cache_holds_the_drawn_splashes_and_crowns_only():
    # a narrow view (crowns of a few pixels, drawn): the record keeps the frame's impacts whose
    # splashes or crowns are drawn, in their order, with their weights and crowns
    sim = _budgeted_simulator(20.0, 20)
    frame = 5
    born = sim._born(frame)
    everything = sim.impacts_for_frame(frame)
    assert len(everything) > 10 * len(born.impacts) and len(born.droplet) > 1000
    assert _held_array_bytes(born) <= _born_bound(born)
    assert np.array_equal(born.impacts.event, everything.event[born.impact_position])
    assert np.array_equal(born.impacts.position_cam_m, everything.position_cam_m[born.impact_position])
    weight = sim._event_weights(everything)
    assert np.array_equal(born.event_weight, weight[born.impact_position])
    assert np.array_equal(born.impact_position[born.event_weight > 0], np.flatnonzero(weight > 0))
    crown = sim._crown_selection(everything)
    assert crown[0].size > 0  # brick forms a corona
    assert np.array_equal(born.impact_position[born.crown[0]], crown[0])
    for a, b in zip(born.crown[1:], crown[1:], strict=True):
        assert np.array_equal(a, b)


def test_a_wide_view_with_a_tight_budget_keeps_a_few_impacts_of_thousands():
    sim = _budgeted_simulator(60.0, 3)
    born = sim._born(5)
    assert len(sim.impacts_for_frame(5)) > 1000 * len(born.impacts) > 0
    assert _held_array_bytes(born) <= _born_bound(born)


def test_the_whole_frames_impacts_exceed_the_birth_cache_bound():
    # the companion: the record with all of the frame's impacts, as it was kept before
    sim = _budgeted_simulator(60.0, 3)
    born = sim._born(5)
    held = _held_array_bytes(born) + _held_array_bytes(sim.impacts_for_frame(5))
    assert held > _born_bound(born), (held, _born_bound(born))


def _peak_bytes(fn) -> int:
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        before = tracemalloc.get_traced_memory()[0]
        fn()
        return tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()


def test_gathering_normals_reads_the_table_without_copying_the_view():
    # the normals are a strided view of the surface table: a take on the view would copy all of
    # it first (24 MB and ~30 ms per call at 1080p); the gather reads the table's rows
    from compositor.impacts._impacts import _gather_normals, _gather_pixels

    geometry, _ = _field()
    flat = np.random.default_rng(2).integers(0, geometry.depth_m.size, 1000)
    got = _gather_normals(geometry, flat)
    assert np.array_equal(got, geometry.normals_cam.reshape(-1, 3)[flat].astype(np.float64), equal_nan=True)
    view_bytes = geometry.normals_cam.nbytes
    assert _peak_bytes(lambda: _gather_normals(geometry, flat)) < 0.25 * view_bytes
    # the companion: the take on the strided view copies the whole view
    assert _peak_bytes(lambda: _gather_pixels(geometry.normals_cam, flat)) >= view_bytes
