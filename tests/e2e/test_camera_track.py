"""--camera: a static track is today's render; a moving one gives world-locked, camera-smeared rain."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from e2e_helpers import rainify, street_args, street_job

FRAMES = range(1, 7)  # the small street's six frames


def _chan(path, rows):
    path.write_text("".join(" ".join(str(v) for v in row) + "\n" for row in rows))
    return path


def _depth_sequence(scene, folder):
    for n in FRAMES:
        shutil.copy(scene["depth"], folder / f"depth.{n:04d}.exr")
    return str(folder / "depth.####.exr")


def _render(job):
    import compositor

    return {f.number: f for f in compositor.render(job)}


def test_a_static_track_renders_what_the_flags_render(small_street, tmp_path):
    identity = _chan(tmp_path / "still.chan", [(n, 0, 0, 0, 0, 0, 0) for n in FRAMES])
    kw = dict(frames="1-2", rain_rate=25.0)
    today = _render(street_job(small_street, tmp_path / "a.mp4", **kw))
    tracked = _render(street_job(small_street, tmp_path / "b.mp4", camera=str(identity), **kw))
    for n in (1, 2):
        assert np.array_equal(today[n].beauty, tracked[n].beauty)
        assert np.array_equal(today[n].layers["splash"], tracked[n].layers["splash"])
        assert today[n].layers["rain"][..., 3].mean() > 1e-3  # there is rain to compare


def test_a_tilted_static_track_is_the_same_as_pitch(small_street, tmp_path):
    # Nuke rx = -10: the camera tilts down by 10 degrees, which --pitch 10 says
    tilted = _chan(tmp_path / "tilt.chan", [(n, 0, 0, 0, -10, 0, 0) for n in FRAMES])
    kw = dict(frames="1", rain_rate=25.0)
    a = _render(street_job(small_street, tmp_path / "a.mp4", pitch=10.0, **kw))[1]
    b = _render(street_job(small_street, tmp_path / "b.mp4", camera=str(tilted), **kw))[1]
    # the two up vectors agree to ~1e-16 (cos/sin vs a rotation matrix): a handful of
    # pixels at most may round the other way
    diff = np.abs(a.beauty - b.beauty)
    assert diff.mean() < 1e-5 and np.mean(diff > 1e-3) < 1e-3


def _gradient_ratio(alpha):
    """Mean |d/dx| over mean |d/dy| of the rain alpha: large for vertical streaks."""
    gx = np.abs(np.diff(alpha, axis=1)).mean()
    gy = np.abs(np.diff(alpha, axis=0)).mean()
    return gx / gy


def _mask_sequence(scene, folder):
    for n in FRAMES:
        shutil.copy(scene["mask"], folder / f"mask.{n:04d}.png")
    return str(folder / "mask.####.png")


def test_a_fast_pan_smears_the_streaks_sideways(small_street, tmp_path):
    depth = _depth_sequence(small_street, tmp_path)
    mask = _mask_sequence(small_street, tmp_path)  # a moving camera needs a mask per frame
    still = _chan(tmp_path / "still.chan", [(n, 0, 0, 0, 0, 0, 0) for n in FRAMES])
    # 15 degrees per frame at 24 fps (360 deg/s): 7.5 degrees, ~20 px at 160 px, per exposure
    pan = _chan(tmp_path / "pan.chan", [(n, 0, 0, 0, 0, -15.0 * (n - 1), 0) for n in FRAMES])
    scene = {**small_street, "depth": depth, "mask": mask}
    kw = dict(frames="2", rain_rate=50.0, splashes=False, fog=False)  # the streaks alone
    a = _render(street_job(scene, tmp_path / "a.mp4", camera=str(still), **kw))[2]
    b = _render(street_job(scene, tmp_path / "b.mp4", camera=str(pan), **kw))[2]
    ra, rb = _gradient_ratio(a.layers["rain"][..., 3]), _gradient_ratio(b.layers["rain"][..., 3])
    assert ra > 1.5  # vertical streaks: edges across x
    assert rb < 0.75 * ra
    # the rain is still there: smearing spreads the same drops' energy (same order of alpha)
    ma, mb = a.layers["rain"][..., 3].mean(), b.layers["rain"][..., 3].mean()
    assert 0.5 < mb / ma < 2.0


def _fail(args):
    proc = rainify(*args, "--no-progress", check=False)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def test_moving_camera_refusals_name_the_problem(small_street, tmp_path):
    pan = _chan(tmp_path / "pan.chan", [(n, 0, 0, 0, 0, 2.0 * n, 0) for n in FRAMES])
    out = tmp_path / "out.mp4"
    line = _fail([*street_args(small_street), "--camera", pan, "-o", out])
    assert "depth.exr" in line and "per-frame depth sequence" in line
    short = _chan(tmp_path / "short.chan", [(n, 0, 0, 0, 0, 0, 0) for n in range(1, 4)])
    line = _fail([*street_args(small_street), "--camera", short, "-o", out])
    assert "short.chan" in line and "no pose for 3" in line
    assert "--up / --pitch" in _fail(
        [*street_args(small_street), "--camera", short, "--pitch", "5", "-o", out]
    )
    assert not out.exists()


@pytest.mark.parametrize("deg", [0.0])
def test_track_units(small_street, tmp_path, deg):
    # a track in centimetres: --units-per-metre 100 gives the same static render as metres
    cm = _chan(tmp_path / "cm.chan", [(n, 250, 100, 0, 0, deg, 0) for n in FRAMES])
    m = _chan(tmp_path / "m.chan", [(n, 2.5, 1.0, 0, 0, deg, 0) for n in FRAMES])
    kw = dict(frames="1", rain_rate=10.0)
    a = _render(street_job(small_street, tmp_path / "a.mp4", camera=str(m), **kw))[1]
    b = _render(street_job(small_street, tmp_path / "b.mp4", camera=str(cm), units_per_metre=100.0, **kw))[1]
    assert np.array_equal(a.beauty, b.beauty)
    assert math.isfinite(float(a.beauty.mean()))
