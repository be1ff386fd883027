"""The figures render (EGSR07 Fig. 1, 7, 9-11 style) and the model curves are densities."""

from __future__ import annotations

import numpy as np

from compositor.cli import main
from compositor.splash import load_material
from compositor.splash.plots import trajectories
from compositor.splash.sampler import (
    sample_splashes,
    sector_count_pmf,
    sector_speed_pdf,
    sector_theta_pdf,
)


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_splash_plot_renders(tmp_path, capsys):
    out = tmp_path / "fig.png"
    assert (
        main(["splash", "plot", "--material", "wood", "--alpha", "30", "--events", "40", "-o", str(out)]) == 0
    )
    w, h = _png_size(out)
    assert w > 1000 and h > 1000


def test_contact_sheet_renders(tmp_path, capsys):
    out = tmp_path / "sheet.png"
    assert main(["splash", "contact-sheet", "-o", str(out)]) == 0
    w, h = _png_size(out)
    assert w > 1500


def test_model_curves_are_normalised():
    m = load_material("wood")
    theta = np.linspace(-90.0, 200.0, 29001)
    speed = np.linspace(0.0, 8.0, 8001)
    for alpha, lo in ((0.0, 0.0), (30.0, 160.0)):
        assert abs(np.trapezoid(sector_theta_pdf(m, alpha, lo, theta), theta) - 1) < 2e-3
        assert abs(np.trapezoid(sector_speed_pdf(m, alpha, lo, speed), speed) - 1) < 1e-4
        assert abs(sector_count_pmf(m, alpha, lo + 10, np.arange(200)).sum() - 1) < 1e-9


def test_trajectories_end_on_the_surface():
    m = load_material("wood")
    s = sample_splashes(m, 30.0, np.random.default_rng(0), n_events=1)
    n = np.array([np.sin(np.radians(30)), 0, np.cos(np.radians(30))])
    for path in trajectories(s, 30.0):
        assert np.all(path[:-1] @ n >= -1e-12)
        assert np.allclose(path[0], 0)
