"""Real footage (issue 16): a photo with stereo-like depth holes through the CLI.

The scene (real_depth_scene.py): a wall at 60 m under a real sky, a ground plane and a post
at 3 m; its depth has bands of NaN along the post's occlusion edges, a strip of missing
data at the left border, 3 % mismatches, and finite garbage in the sky, which the mask
labels "sky". Rendered at 100 mm/h with the drawn drops ending at 1 m (``--far 1``), so
every surface is in the rain fog and no surface occludes a drawn streak: the streak layer
is the same for any depth, and a second render with ``--no-fog`` gives each pixel's fog
alpha exactly, a = (A - A_streaks) / (1 - A_streaks).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from e2e_helpers import rainify, read_exr_channels
from real_depth_scene import GROUND, POST_COLS, POST_TOP_ROW, SKY, WALL, write_scene
from scipy import integrate

RAIN_MM_H = 100.0
FAR_M = 1.0
#: how far rain extends in front of the sky: the fog module's documented choice (rain.fog)
SKY_DEPTH_M = 1000.0
#: the AOVs are half floats (11-bit mantissa): each value is within 2.5e-4 of the truth below
#: 1, and the fog recovery divides by 1 - A_streaks >= 0.5 where it is used: 4e-3 is twice
#: the worst case
HALF_TOL = 4e-3


def _extinction_per_m(rain_mm_h: float) -> float:
    """β = ∫ n(D) π (D/2)² dD of Marshall–Palmer drops (N0 = 8000 m⁻³ mm⁻¹, Λ = 4.1 R^-0.21
    mm⁻¹, docs/design.md §7) over the drop field's 0.5-6 mm (compositor.rain.drops), integrated here."""
    lam = 4.1 * rain_mm_h**-0.21
    value, _ = integrate.quad(lambda d: 8000.0 * math.exp(-lam * d) * math.pi * (d * 1e-3 / 2) ** 2, 0.5, 6.0)
    return value


def _fog_alpha(depth_m: np.ndarray) -> np.ndarray:
    """Fog alpha a surface at ``depth_m`` implies (NaN = sky at 1 km): 1 - exp(-β (z - far))."""
    z = np.where(np.isfinite(depth_m), np.minimum(depth_m, SKY_DEPTH_M), SKY_DEPTH_M)
    return 1.0 - np.exp(-_extinction_per_m(RAIN_MM_H) * np.maximum(z - FAR_M, 0.0))


def _render(s, tmp_path, name, *extra):
    aov = tmp_path / f"{name}.####.exr"
    rainify(
        s["photo"],
        "--depth",
        s["depth"],
        "--mask",
        s["mask"],
        "--materials",
        s["materials"],
        "--env",
        s["env"],
        "--rain-rate",
        RAIN_MM_H,
        "--far",
        FAR_M,
        "--seed",
        "3",
        "--no-splashes",
        "--no-progress",
        "-o",
        tmp_path / f"{name}.png",
        "--aov",
        aov,
        *extra,
    )
    return read_exr_channels(tmp_path / f"{name}.0001.exr")["rain.A"]


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("real_depth")
    s = write_scene(tmp)
    streaks = _render(s, tmp, "streaks", "--no-fog")
    fill = _render(s, tmp, "fill")
    sky_holes = _render(s, tmp, "holes_sky", "--holes", "sky")
    usable = streaks <= 0.5  # where a streak covers less than half the pixel
    fog = {
        k: np.where(usable, (a - streaks) / (1.0 - streaks), np.nan)
        for k, a in [("fill", fill), ("sky", sky_holes)]
    }
    return s, fill, fog, usable


def test_the_independent_extinction_is_the_fog_modules():
    from compositor.rain.fog import rain_extinction_per_m

    assert _extinction_per_m(RAIN_MM_H) == pytest.approx(rain_extinction_per_m(RAIN_MM_H), rel=1e-6)


def test_no_veil_outside_the_sky_and_the_sky_keeps_its_fog(renders):
    from compositor.io import read_depth

    s, _fill, fog, usable = renders
    labels, truth = s["labels"], s["truth_depth"]
    assert usable.mean() > 0.99  # the streaks of --far 1 are sparse: nearly every pixel is checked
    not_sky = (labels != SKY) & usable
    depth = read_depth(s["depth"])
    depth.set_sky(labels == SKY)
    filled = depth.for_index(0)
    a = fog["fill"]
    # no pixel outside the sky has more fog than its filled depth implies (nor less: it is that fog)
    implied = _fog_alpha(filled)
    assert np.all(a[not_sky] <= implied[not_sky] + HALF_TOL), (a - implied)[not_sky].max()
    np.testing.assert_allclose(a[not_sky], implied[not_sky], atol=HALF_TOL)
    # and the filled depth implies the fog of the true surface: the fill is exact on this
    # scene's planes (10 %: the rows where the ground meets the wall, 59.4 m against 60 m)
    true_fog = _fog_alpha(np.where(labels == SKY, np.nan, truth))
    np.testing.assert_allclose(implied[not_sky], true_fog[not_sky], rtol=0.1)
    sky = (labels == SKY) & usable
    assert sky.sum() > 3000
    np.testing.assert_allclose(a[sky], true_fog[sky], rtol=0.01)  # the sky, garbage depth and all
    assert true_fog[sky].min() > 0.9 and true_fog[labels == WALL].max() < 0.2


def test_rain_at_the_holes_matches_the_surface_next_to_them(renders):
    s, fill, _fog, _usable = renders
    labels, holes = s["labels"], s["holes"]
    left = POST_COLS.start
    rows = np.arange(labels.shape[0])[:, None]
    cols = np.arange(labels.shape[1])[None, :]
    regions = {
        # the occlusion band left of the post against the 8 columns left of it, per surface
        "occlusion band, wall": (
            (cols >= left - 8) & (cols < left),
            (cols >= left - 16) & (cols < left - 8),
            WALL,
        ),
        "occlusion band, ground": (
            (cols >= left - 8) & (cols < left),
            (cols >= left - 16) & (cols < left - 8),
            GROUND,
        ),
        # the band above the post's top edge against the wall in the same rows beside it
        "above the post": (
            (cols >= POST_COLS.start) & (cols < POST_COLS.stop),
            (cols >= POST_COLS.stop) & (cols < POST_COLS.stop + 20),
            WALL,
        ),
        "border strip, wall": (cols < 12, (cols >= 12) & (cols < 24), WALL),
        "border strip, ground": (cols < 12, (cols >= 12) & (cols < 24), GROUND),
    }
    for name, (where, beside, label) in regions.items():
        in_rows = (
            (rows >= POST_TOP_ROW - 4) & (rows < POST_TOP_ROW) if name == "above the post" else rows >= 0
        )
        hole = where & in_rows & holes & (labels == label)
        ref = beside & in_rows & ~holes & (labels == label)
        # the same rows on both sides (the ground's depth depends on the row only)
        shared = np.intersect1d(np.nonzero(hole)[0], np.nonzero(ref)[0])
        hole &= np.isin(rows, shared)
        ref &= np.isin(rows, shared)
        assert hole.sum() >= 20 and ref.sum() >= 20, name
        a_hole, a_ref = float(fill[hole].mean()), float(fill[ref].mean())
        assert a_hole == pytest.approx(a_ref, rel=0.10), name


def test_the_check_catches_holes_rendered_as_sky(renders):
    """The companion: with --holes sky (the old behaviour) the holes are a veil of sky fog."""
    s, _fill, fog, _usable = renders
    labels, holes, truth = s["labels"], s["holes"], s["truth_depth"]
    implied = _fog_alpha(truth)
    a = fog["sky"]
    at_holes = holes & np.isfinite(a)
    assert (a[at_holes] > implied[at_holes] + 0.5).mean() > 0.99  # ~0.96 where ~0.02-0.17 is due
    assert np.all(labels[holes] != SKY)


def test_filled_pixels_keep_their_labels_for_splashes(renders):
    from compositor.pipeline import Scene
    from compositor.settings import RenderJob

    s = renders[0]
    job = RenderJob(
        input=str(s["photo"]),
        depth=str(s["depth"]),
        mask=str(s["mask"]),
        materials=str(s["materials"]),
        env=str(s["env"]),
        output="unused.png",
        progress=False,
    )
    scene = Scene.load(job)
    geometry = scene.geometry(0)
    labels, holes = s["labels"], s["holes"]
    ground_holes = holes & (labels == GROUND)
    # splashes land where a pixel has depth, a normal and a material: filled ground does
    assert np.isfinite(geometry.depth_m[ground_holes]).all()
    assert np.isfinite(geometry.normals_cam[ground_holes]).all(axis=1).mean() > 0.95
    assert (geometry.labels[ground_holes] == GROUND).all() and geometry.materials[GROUND] is not None
    # up-facing there, as the ground is (the camera is level: up = -y)
    assert (geometry.normals_cam[ground_holes][:, 1] < -0.99).mean() > 0.95
    assert np.isnan(geometry.depth_m[labels == SKY]).all() and geometry.materials[SKY] is None
    assert "27.8 % of the pixels have no surface (4000 pixels of sky" in scene.notices[0]
    assert "1693 pixels (11.8 %) without depth were filled" in scene.notices[0]


def test_bad_depth_settings_are_one_line_and_write_nothing(tmp_path):
    s = write_scene(tmp_path)
    common = [
        s["photo"],
        "--mask",
        s["mask"],
        "--materials",
        s["materials"],
        "--env",
        s["env"],
        "--no-progress",
    ]
    out = tmp_path / "out.png"
    cases = [
        (["--depth", s["depth"], "--holes", "error"], "depth.exr: 1693 pixels (11.8 %) have no depth"),
        (["--depth", s["depth"], "--depth-kind", "inverse"], "--depth-kind inverse needs --depth-range"),
        (["--depth", s["depth"], "--depth-kind", "disparity", "--focal-px", "140"], "needs --baseline-m"),
        (["--depth", s["depth"], "--depth-range", "1,5"], "--depth-range is for --depth-kind inverse"),
    ]
    np.save(tmp_path / "flat.npy", np.full((90, 160), 0.5, np.float32))
    cases.append(
        (
            ["--depth", tmp_path / "flat.npy", "--depth-kind", "inverse", "--depth-range", "1,20"],
            "flat.npy: has a single value",
        )
    )
    for args, message in cases:
        proc = rainify(*common, *args, "-o", out, check=False)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr, proc.stderr
        assert not out.exists() and not list(tmp_path.glob("out*"))
