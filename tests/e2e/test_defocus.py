"""--defocus through the CLI (issue 15 §4): the drops near the lens are blurred by the thin
lens, the rain keeps its energy."""

from __future__ import annotations

import numpy as np
from e2e_helpers import rainify, read_exr_channels, write_exr
from scipy.ndimage import gaussian_filter


def _rain_alpha(tmp_path, *flags):
    w, h = 192, 108
    write_exr(tmp_path / "plate.0001.exr", np.full((h, w, 3), 0.2, np.float32), ["R", "G", "B"])
    # a wall 1.5 m away: only the rain near the lens is seen, 0.5-3 px out of focus at f/1.4
    write_exr(tmp_path / "depth.exr", np.full((h, w), 1.5, np.float32), ["Z"])
    write_exr(tmp_path / "env.exr", np.full((16, 32, 3), 1.0, np.float32), ["R", "G", "B"])
    tag = "_".join(f.strip("-") for f in flags) or "pinhole"
    rainify(
        tmp_path / "plate.####.exr",
        "--depth",
        tmp_path / "depth.exr",
        "--env",
        tmp_path / "env.exr",
        "--rain-rate",
        "50",
        "--no-splashes",
        "--no-fog",
        "-o",
        tmp_path / f"out_{tag}.####.exr",
        "--aov",
        tmp_path / f"aov_{tag}.####.exr",
        "--no-progress",
        *flags,
    )
    return read_exr_channels(tmp_path / f"aov_{tag}.0001.exr")["rain.A"].astype(np.float64)


def test_defocus_blurs_the_near_rain_and_keeps_its_energy(tmp_path):
    sharp = _rain_alpha(tmp_path)
    soft = _rain_alpha(tmp_path, "--defocus", "--focus-m", "20", "--f-number", "1.4")
    assert sharp.sum() > 5.0
    # the same drops: the rain's alpha within 10 % (energy kept; the alpha clamp and the
    # frame's edges take a little more of the sharp drops and of the wider blurred ones)
    assert abs(soft.sum() / sharp.sum() - 1.0) < 0.10

    def fine_detail(a):
        return np.abs(a - gaussian_filter(a, 1.0)).mean()

    # blurred near streaks: far less pixel-scale detail
    assert fine_detail(soft) < 0.6 * fine_detail(sharp)
