"""The benchmark's per-preset sampler table (``rainify bench``, issue 3's speed figure)."""

from __future__ import annotations

import numpy as np

from compositor.bench import _sampler_presets_line, sampler_by_preset


def test_sampler_by_preset_reports_every_named_material_and_the_summary_line():
    # 2000 impacts (~0.8M droplets of wood, ~0.13M of plastic): at 200 the fixed cost of a call
    # was a third of plastic's time and one stall of the shared machine could swap the two.
    n = 2000
    by = sampler_by_preset(n_events=n, names=["plastic", "wood"])
    assert set(by) == {"plastic", "wood"}
    for row in by.values():
        assert row["seconds"] > 0
        np.testing.assert_allclose(row["seconds_per_100k"], row["seconds"] * 1e5 / n)
    # wood throws several times more droplets per splash than plastic (docs/figure12.md)
    assert by["wood"]["droplets_per_impact"] > 3 * by["plastic"]["droplets_per_impact"]
    (line,) = _sampler_presets_line({"splash_sampler_by_preset": by})
    assert "all 2 presets" in line and "slowest wood" in line and "fastest plastic" in line
