"""Crowns are lit by the scene (issue 15 §2): their sheets take the environment's light as a
droplet does, so a darker environment gives darker crowns, in proportion."""

from __future__ import annotations

import numpy as np
from e2e_helpers import REPO, read_exr_channels, street_job, write_exr

from compositor.pipeline import FrameRenderer, Scene

#: The bundled 640x360 street: at 160x90 its crowns are too small to draw (CROWN_MIN_RADIUS_PX).
SAMPLE = {
    k: REPO / "samples" / "street" / f
    for k, f in (
        ("input", "street.mp4"),
        ("depth", "depth.exr"),
        ("mask", "mask.png"),
        ("materials", "materials.toml"),
        ("env", "env.exr"),
    )
}


def _crowns(tmp_path, env_scale: float, frame: int = 3):
    """(K, 3) crown radiance of ``frame`` and the crowns' rendered layer, env scaled."""
    env = read_exr_channels(SAMPLE["env"])
    rgb = np.stack([env[c] for c in ("R", "G", "B")], -1) * env_scale
    path = tmp_path / f"env_{env_scale:g}.exr"
    write_exr(path, rgb, ["R", "G", "B"])
    scene = dict(SAMPLE, env=path)
    r = FrameRenderer(Scene.load(street_job(scene, tmp_path / "o.mp4", rain_rate=100.0, streaks=False)))
    try:
        vertices, radiance, alpha = r.prepare(frame).crowns.sheets()
        layer = r.renderer.render_triangles(vertices, radiance, alpha)
    finally:
        r.release()
    return np.asarray(radiance, np.float64), layer.astype(np.float64)


def test_crowns_follow_the_environment_in_proportion(tmp_path):
    """Under a 20x brighter environment the crowns are 20x brighter (within 10 %), as the light
    they reflect and transmit is; with the same geometry, their coverage is the same."""
    dark_rad, dark = _crowns(tmp_path, 0.1)
    bright_rad, bright = _crowns(tmp_path, 2.0)
    assert dark_rad.shape[0] > 10  # the 100 mm/h street has crowns on concrete and asphalt
    np.testing.assert_allclose(dark[..., 3], bright[..., 3], rtol=1e-6, atol=1e-7)  # same sheets
    lit = bright[..., 3] > 1e-3
    ratio = bright[lit, :3].sum(0) / dark[lit, :3].sum(0)
    np.testing.assert_allclose(ratio, 20.0, rtol=0.10)
    # dark under the dark environment (the old constant white crowns were 1.0 under any light,
    # a ratio of 1, which the 10 % check above rejects)
    assert dark_rad.max() < 0.5
