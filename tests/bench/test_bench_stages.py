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
