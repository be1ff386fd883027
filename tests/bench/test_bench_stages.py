"""The benchmark's stage figures (issue 17): the steady-state frame split into its stages and
the impact sampling, on a small street (the full 1080p run is ``rainify bench``)."""

from __future__ import annotations

import numpy as np
import pytest

from compositor import bench


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    return bench._make_scene(tmp_path_factory.mktemp("street"), 192, 108, 8)


def test_every_stage_of_a_steady_state_frame_is_measured(street):
    stages = bench.frame_stage_seconds(street, frames=2, warmup=2)
    assert tuple(stages) == bench.FRAME_STAGES
    # each stage ran (a renamed kernel or method would leave its stage at 0 or raise)
    assert all(v > 0 for v in stages.values()), stages
    line = bench._fresh_latency_lines({"frame_stages_1080p_25mm_s": stages})[0]
    assert "droplet deposition (CPU kernel)" in line and line.count("%") == len(stages)


def test_impact_sampling_is_timed(street):
    assert 0 < bench.impact_sampling_seconds(street, frames=2) < 5.0


def test_the_fresh_process_runs_measure_this_package_from_any_working_folder(street, tmp_path, monkeypatch):
    # python -c puts the working folder first on sys.path: a checkout there (here a decoy that
    # cannot be imported) must not be what the peak-RSS and first-frame runs measure
    import av

    decoy = tmp_path / "elsewhere" / "compositor"
    decoy.mkdir(parents=True)
    (decoy / "__init__.py").write_text("raise ImportError('the decoy checkout was imported')\n")
    monkeypatch.chdir(decoy.parent)
    out = tmp_path / "mem.mp4"
    peak_mib = bench._peak_rss_of_run(street, str(out), 2, 25.0)
    assert 50 < peak_mib < 4096  # a whole rainify process: more than the interpreter, less than the machine
    with av.open(str(out)) as c:
        assert sum(1 for _ in c.decode(video=0)) == 2


def test_the_depth_sequence_has_a_frame_of_its_own_holes_per_frame(street, tmp_path):
    # the bench's depth-sequence run: one file per frame, each the scene's depth with 2 %
    # holes of its own, so every frame's geometry, hole filling and births are new
    from compositor.io._images import read_image_raw

    pattern = bench._depth_sequence(street["depth"], tmp_path / "seq", 3)
    frames = [read_image_raw(pattern.replace("####", f"{k:04d}"))[..., 0] for k in (1, 2, 3)]
    depth = read_image_raw(street["depth"])[..., 0]
    for f in frames:
        holes = np.isnan(f)
        assert 0.01 < holes.mean() < 0.03 and np.array_equal(f[~holes], depth[~holes])
    assert not np.array_equal(np.isnan(frames[0]), np.isnan(frames[1]))
    line = bench._depth_sequence_lines({"depth_sequence_1080p_25mm": {"fps": 1.0, "cost_over_static": 1.5}})
    assert line and "1.50x" in line[0]
