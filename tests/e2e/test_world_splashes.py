"""World-locked splashes (issue 19 items 3 and 4b): a crane-dolly-pan over a known ground plane.

The poses and the ground are the test's own (``world_splash_scene``); rainify reads them back
from a CSV track and per-frame depth. Tolerance 1 mm throughout: the depth is float32 (about
1 µm at 10 m), the geometry's points and normals float32, the exports' CSV columns have
micrometre decimals; the camera-locked companion is off by tens of centimetres (the crane
rises 6 cm a frame), so 1 mm separates the two by more than two orders of magnitude.
"""

from __future__ import annotations

import numpy as np
import pytest
from e2e_helpers import rainify, read_exr_channels
from world_splash_scene import FOCAL_PX, make_scene, world_from_camera

from compositor._constants import GRAVITY_M_S2

FPS = 24.0  # image sequences play at 24 frames/s
TOL_M = 1e-3
GRAVITY_WORLD = np.array([0.0, -GRAVITY_M_S2, 0.0])  # the track's world is y-up


@pytest.fixture(scope="module")
def ground(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("world_splashes"))


def _job(paths, out, **kw):
    from compositor.settings import RenderJob

    settings = dict(
        focal_px=FOCAL_PX,
        rain_rate=25.0,
        splash_density=0.3,
        export_particles="p.####.csv",
        export_splashes="s.####.csv",
    )
    settings.update(kw)
    return RenderJob(output=str(out), progress=False, **paths, **settings)


def _render(job):
    import compositor

    return {f.number: f for f in compositor.render(job)}


def _to_world(m, p):
    return p @ m[:3, :3].T + m[:3, 3]


def _frames_and_droplets(job, numbers):
    """``{k: RenderedFrame}`` and ``{k: FrameInputs}`` (the droplets the renderer draws) of frames
    ``numbers``, rendered in one process over a black plate (the layers do not depend on it)."""
    from compositor.pipeline.frame import FrameRenderer
    from compositor.pipeline.scene import Scene

    scene = Scene.load(job)
    renderer = FrameRenderer(scene)
    frames, inputs = {}, {}
    try:
        black = np.zeros((scene.intrinsics.height, scene.intrinsics.width, 3), np.float32)
        for k in numbers:
            inputs[k] = renderer.prepare(k)
            frames[k] = renderer.render(k, black, inputs[k])
    finally:
        renderer.release()
    return frames, inputs


@pytest.fixture(scope="module")
def dolly(ground, tmp_path_factory):
    """Frames 5-8 rendered in one go, with the droplets drawn in each."""
    return _frames_and_droplets(_job(ground, tmp_path_factory.mktemp("out") / "a.mp4"), range(5, 9))


def _errors(frames, inputs):
    """Max errors [m] of (i) impacts off the ground, (ii) a droplet's world origin moving between
    frames, (iii) exported camera-frame particles vs the world export through the known pose,
    (iv) drawn droplets vs the world export's flights through the known sub-frame poses."""
    from compositor.impacts import EVENT_STRIDE
    from compositor.impacts._export import particle_columns, splash_columns

    on_ground, known_pose, origins = [], [], {}
    for n, f in frames.items():
        ev = splash_columns(f.splash_events, "world")
        on_ground.append(np.abs(ev["y"]))
        cols = particle_columns(f.particles, "world")
        world = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)
        vel = np.stack([cols["vx"], cols["vy"], cols["vz"]], axis=1)
        known_pose.append(
            np.linalg.norm(_to_world(world_from_camera(n), f.particles.position_cam_m) - world, axis=1)
        )
        # p(a) = o + v0 a + g a^2 / 2 and v(a) = v0 + g a: the origin o = p - v a + g a^2 / 2,
        # from the camera-frame rows through the known pose (independent of the world export)
        m = world_from_camera(n)
        p_known = _to_world(m, f.particles.position_cam_m)
        v_known = f.particles.velocity_m_s @ m[:3, :3].T
        age = cols["age"][:, None]
        origin = p_known - v_known * age + 0.5 * GRAVITY_WORLD * age**2
        for key, o in zip(
            zip(cols["event"].tolist(), cols["droplet"].tolist(), strict=True), origin, strict=True
        ):
            origins.setdefault(key, []).append(o)
    spread = [np.ptp(np.array(v), axis=0).max() for v in origins.values() if len(v) > 1]
    # (iv) every drawn droplet at every sub-frame time, through the frame's known poses, is
    # where the world export's flight of a droplet of its own splash puts it
    from scipy.spatial import cKDTree

    drawn = []
    for k, f in frames.items():
        cols = particle_columns(f.particles, "world")
        world = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)
        vel = np.stack([cols["vx"], cols["vy"], cols["vz"]], axis=1)
        batch = inputs[k].droplets
        event = (batch.splash_id >> 32) * EVENT_STRIDE + (batch.splash_id & 0xFFFFFFFF)
        s_count = batch.positions_cam_m.shape[0]
        exposure_s = 0.5 / FPS  # the default 180-degree shutter
        for s in range(s_count):
            t = k / FPS + (s + 0.5) / s_count * exposure_s
            seen = np.flatnonzero(np.isfinite(batch.positions_cam_m[s, :, 0]))
            p_world = _to_world(world_from_camera(t * FPS), batch.positions_cam_m[s, seen].astype(np.float64))
            dt = (t - cols["time_s"])[:, None]
            dist, nearest = cKDTree(world + vel * dt + 0.5 * GRAVITY_WORLD * dt**2).query(p_world)
            drawn.append(np.where(cols["event"][nearest] == event[seen], dist, np.inf))
    drawn = np.concatenate(drawn)
    return {
        "on_ground": float(np.concatenate(on_ground).max()),
        "origin_spread": float(max(spread)),
        "known_pose": float(np.concatenate(known_pose).max()),
        "drawn": float(drawn.max()),
        "n_events": int(sum(len(f.splash_events) for f in frames.values())),
        "n_tracked": len(spread),
        "n_drawn": len(drawn),
    }


def test_splashes_stay_on_the_world_ground(dolly):
    frames, inputs = dolly
    e = _errors(frames, inputs)
    assert e["n_events"] > 100 and e["n_tracked"] > 1000 and e["n_drawn"] > 1000, e  # heavy enough
    assert e["on_ground"] < TOL_M, e
    assert e["origin_spread"] < TOL_M, e
    assert e["known_pose"] < TOL_M, e
    assert e["drawn"] < TOL_M, e
    # the origins sit one droplet radius above the ground, along its normal (world +y)
    cols = frames[6].particles
    assert cols.radius_m.size and np.all(cols.radius_m < 5e-3)
    # and the splashes are drawn
    assert all(f.layers["splash"][..., 3].sum() > 1.0 for f in frames.values())


def test_camera_locked_splashes_fail_the_world_checks(ground, tmp_path, monkeypatch):
    from compositor.pipeline.scene import Scene

    # the bug this guards against: every frame given the first frame's pose, so the splashes
    # ride along with the camera
    real = Scene.shot_from_camera
    monkeypatch.setattr(Scene, "shot_from_camera", lambda self, frame: real(self, 1.0))
    e = _errors(*_frames_and_droplets(_job(ground, tmp_path / "b.mp4"), range(7, 9)))
    assert e["on_ground"] > 10 * TOL_M, e
    assert e["origin_spread"] > 10 * TOL_M, e
    assert e["known_pose"] > 10 * TOL_M, e
    assert e["drawn"] > 10 * TOL_M, e


def test_a_chunk_renders_the_same_frames(ground, dolly, tmp_path):
    frames, _ = dolly
    chunk = _render(_job(ground, tmp_path / "c.mp4", frames="7-8"))
    for n in (7, 8):
        for layer in ("splash", "rain"):
            assert np.array_equal(chunk[n].layers[layer], frames[n].layers[layer])
        assert np.array_equal(chunk[n].particles.position_cam_m, frames[n].particles.position_cam_m)
        assert np.array_equal(chunk[n].particles.id, frames[n].particles.id)
    assert frames[8].layers["splash"][..., 3].sum() > 1.0


def test_the_cli_exports_world_coordinates_for_a_moving_camera(ground, tmp_path):
    from compositor.impacts import read_ply

    out = tmp_path / "rain.####.png"
    rainify(
        ground["input"], "--depth", ground["depth"], "--mask", ground["mask"],
        "--materials", ground["materials"], "--camera", ground["camera"], "--focal-px", FOCAL_PX,
        "--rain-rate", 25, "--splash-density", 0.3, "--frames", "3-4", "-o", out,
        "--export-particles", tmp_path / "p.####.ply", "--export-splashes", tmp_path / "s.####.csv",
        "--aov", tmp_path / "aov.####.exr", "--no-streaks", "--no-progress",
    )  # fmt: skip
    cols, comments = read_ply(tmp_path / "p.0004.ply")
    assert any(c.startswith("frame world: the camera track's world frame") for c in comments), comments
    assert cols["x"].size > 100
    # the droplets fly above the ground (world y up), not around the camera's origin; the
    # landing search steps 1 ms, so a droplet may end up to one step's flight below it
    from compositor.impacts._ballistics import LANDING_STEP_S

    speed = np.sqrt(cols["vx"] ** 2 + cols["vy"] ** 2 + cols["vz"] ** 2)
    assert np.all(cols["y"] > -(speed * LANDING_STEP_S + TOL_M))
    assert np.median(cols["y"]) > 1e-3
    rows = np.genfromtxt(tmp_path / "s.0004.csv", delimiter=",", names=True, dtype=None, encoding="ascii")
    assert rows.size > 10
    assert np.abs(rows["y"]).max() < TOL_M
    # in world coordinates the camera's ~1.7 m height is not in them: the ground is y = 0
    assert np.abs(rows["nx"]).max() < 1e-3 and np.allclose(rows["ny"], 1.0, atol=1e-3)
    # the image: the splashes are drawn (where: test_splashes_stay_on_the_world_ground checks the
    # renderer's droplets against the known poses), and the beauty holds them (--no-streaks)
    aov = read_exr_channels(tmp_path / "aov.0004.exr")
    assert aov["splash.A"].sum() > 1.0 and np.mean(aov["splash.A"] > 1e-3) > 0.05
