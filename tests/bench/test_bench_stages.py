"""The benchmark's stage figures (issue 17): the steady-state frame split into its stages and
the impact sampling, on a small street (the full 1080p run is ``rainify bench``)."""

from __future__ import annotations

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
