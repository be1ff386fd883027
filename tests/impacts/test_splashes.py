"""Splashes in the scene: droplets per splash by material, down-slope bias, occlusion by the
surface, continuity across frames, crowns, level-of-detail energy."""

from __future__ import annotations

import numpy as np
import pytest
from impacts_helpers import patch_geometry, simple_material
from scipy import special

from compositor._constants import REFERENCE_IMPACT_SPEED_M_S
from compositor.impacts import SplashSettings, SplashSimulator
from compositor.splash import crown_size_m, load_material
from compositor.splash.sampler import inclination_fade, sector_centres_deg

FPS = 24.0
G = 9.81


@pytest.fixture(scope="module")
def wood():
    return load_material("wood")


@pytest.fixture(scope="module")
def plastic():
    return load_material("plastic")


def _expected_count(material, alpha_deg, impact_speed_m_s, mu_scale=1.0):
    """E[droplets] of each splash: 18 sectors of round(Gaussian(mu, sigma)) clipped at 0.

    E[max(0, round(Y))] = sum_{k>=1} P(Y >= k - 1/2), the counts scaled by (V/V_ref)^2 (docs/design.md §5).
    """
    c = (impact_speed_m_s / REFERENCE_IMPACT_SPEED_M_S) ** 2 * inclination_fade(alpha_deg)
    a = np.clip(alpha_deg, 0, 50)[:, None]
    phi = sector_centres_deg()[None, :]
    mu = material.evaluate("mu_N", a, phi) * c[:, None] * mu_scale
    sd = np.maximum(material.evaluate("sigma_N", a, phi), 1e-9) * c[:, None]
    k = np.arange(1, 80)[None, None, :]
    return special.ndtr((mu[..., None] - k + 0.5) / sd[..., None]).sum(axis=(1, 2))


@pytest.fixture(scope="module")
def split_ground(wood, plastic):
    """Exported particles of a ground plane split into wood (left) and plastic (right).

    The export holds the drawn splashes only (issue 18): with the level of detail off every
    splash is drawn and exported, with weight 1.
    """
    geometry, _ = patch_geometry(materials={})
    labels = np.where(np.isfinite(geometry.depth_m), 1, -1).astype(np.int32)
    labels[:, 32:] = np.where(labels[:, 32:] >= 0, 2, -1)
    geometry, _ = patch_geometry(labels=labels, materials={1: wood, 2: plastic})
    sim = SplashSimulator(
        geometry, 50.0, FPS, 0.5 / FPS, seed=21, settings=SplashSettings(max_droplet_age_s=0.02, lod=False)
    )
    droplets = {1: 0, 2: 0}
    events = {1: 0, 2: 0}
    expected = {1: [], 2: [], "off": {1: [], 2: []}}
    for k in range(30):
        imp = sim.impacts_for_frame(k)
        _, table = sim.droplets_for_exposure(k)
        born = table.birth_frame == k
        assert np.all(table.weight == 1.0)
        for label, material in ((1, wood), (2, plastic)):
            mine = imp.material_id == label
            droplets[label] += int(np.sum(table.material_id[born] == label))
            events[label] += int(mine.sum())
            expected[label].append(_expected_count(material, imp.alpha_deg[mine], imp.impact_speed_m_s[mine]))
            expected["off"][label].append(
                _expected_count(material, imp.alpha_deg[mine], imp.impact_speed_m_s[mine], mu_scale=1.05)
            )
    return droplets, events, expected


def test_wood_has_6_6_times_more_droplets_per_splash_than_plastic(split_ground):
    droplets, events, _ = split_ground
    assert events[1] > 700 and events[2] > 700
    ratio = (droplets[1] / events[1]) / (droplets[2] / events[2])
    assert abs(ratio / (17.02 / 2.57) - 1.0) < 0.10, ratio


def test_droplets_per_splash_match_the_model_expectation(split_ground):
    droplets, _, expected = split_ground
    for label in (1, 2):
        assert abs(droplets[label] / np.concatenate(expected[label]).sum() - 1.0) < 0.025


def test_droplet_count_check_fails_for_mu_n_off_by_5_percent(split_ground):
    droplets, _, expected = split_ground
    for label in (1, 2):
        assert abs(droplets[label] / np.concatenate(expected["off"][label]).sum() - 1.0) > 0.025


def _image_velocity(intr, p, v):
    """d/dt of the projection of p moving at v, (M, 2) px/s."""
    z = p[:, 2:3]
    f = np.array([intr.fx, intr.fy])
    return f * (v[:, :2] * z - p[:, :2] * v[:, 2:3]) / (z * z)


@pytest.fixture(scope="module")
def inclined(wood):
    geometry, normal = patch_geometry(plane_tilt_deg=30.0, tilt_about="forward", materials={0: wood})
    sim = SplashSimulator(geometry, 30.0, FPS, 0.5 / FPS, seed=8, settings=SplashSettings(lod=False))
    return geometry, normal, sim


def _expected_down_up_ratio(material, alpha_deg):
    """Model expectation of (droplets with |phi| < 90°) / (|phi| > 90°) at one inclination."""
    phi = sector_centres_deg()
    mu = material.evaluate("mu_N", alpha_deg, phi)
    sd = np.maximum(material.evaluate("sigma_N", alpha_deg, phi), 1e-9)
    k = np.arange(1, 80)[None, :]
    per_sector = special.ndtr((mu[:, None] - k + 0.5) / sd[:, None]).sum(axis=1)
    return per_sector[np.abs(phi) < 90].sum() / per_sector[np.abs(phi) > 90].sum()


def test_on_a_30_degree_plane_droplets_fly_down_slope_in_the_image(inclined, wood):
    geometry, normal, sim = inclined
    up = geometry.up_cam
    down_slope = normal - np.dot(normal, up) * up
    down_slope /= np.linalg.norm(down_slope)
    p, v = [], []
    for k in (4, 5):
        imp = sim.impacts_for_frame(k)
        np.testing.assert_allclose(imp.alpha_deg, 30.0, atol=0.5)
        _, table = sim.droplets_for_exposure(k)
        born = (table.birth_frame == k) & (table.age_s == 0)  # at launch
        p.append(table.position_cam_m[born])
        v.append(table.velocity_m_s[born])
    p, v = np.concatenate(p), np.concatenate(v)
    assert p.shape[0] > 2000
    intr = geometry.intrinsics
    slope_img = _image_velocity(intr, p, np.broadcast_to(down_slope, p.shape))
    assert np.all(np.abs(slope_img[:, 0]) > 5 * np.abs(slope_img[:, 1]))  # down-slope is across the image
    along = np.sum(_image_velocity(intr, p, v) * slope_img, axis=1)
    n_down, n_up = int(np.sum(along > 0)), int(np.sum(along < 0))
    # More than twice as many droplets fly down-slope as up-slope (issue 5), and the simulated
    # image-space ratio is the model's own half-plane ratio (~2.6 for the wood preset at 30°).
    assert n_down > 2.0 * n_up, (n_down, n_up)
    expected = _expected_down_up_ratio(wood, 30.0)
    assert abs((n_down / n_up) / expected - 1.0) < 0.08, (n_down, n_up, expected)
    # the same in 3D: launch velocities point down-slope more often
    assert np.sum(v @ down_slope > 0) > 2.0 * np.sum(v @ down_slope < 0)


def test_no_droplet_is_drawn_inside_or_behind_the_surface(inclined):
    geometry, normal, sim = inclined
    for k in (4, 5):
        batch, _ = sim.droplets_for_exposure(k)
        pos = batch.positions_cam_m.reshape(-1, 3).astype(np.float64)
        pos = pos[np.all(np.isfinite(pos), axis=1)]
        assert pos.shape[0] > 1000
        assert np.all(pos @ normal + 1.5 >= -1e-6)  # in front of the analytic plane
        # planar z no deeper than the plane along the droplet's own ray (float32 positions)
        ray = pos / pos[:, 2:3]
        plane_z = -1.5 / (ray @ normal)
        assert np.all(pos[:, 2] <= plane_z * (1 + 1e-6))
        xy = geometry.intrinsics.project(pos)
        assert np.all((xy >= 0) & (xy < [geometry.intrinsics.width, geometry.intrinsics.height]))


def test_droplets_hidden_behind_a_foreground_pole_are_not_drawn(wood):
    ground, _ = patch_geometry(materials={})
    depth = ground.depth_m.copy()
    depth[:, 30:34] = 1.0  # a pole 1 m from the camera in front of the ground
    labels = np.where(np.isfinite(depth), 0, -1).astype(np.int32)
    labels[:, 30:34] = -1
    from compositor.scene.geometry import build_scene_geometry

    geometry = build_scene_geometry(
        depth, ground.intrinsics, ground.up_cam, labels=labels, materials={0: wood}
    )
    sim = SplashSimulator(geometry, 50.0, FPS, 0.5 / FPS, seed=3, settings=SplashSettings(lod=False))
    batch, _ = sim.droplets_for_exposure(6)
    pos = batch.positions_cam_m.reshape(-1, 3).astype(np.float64)
    pos = pos[np.all(np.isfinite(pos), axis=1)]
    xy = geometry.intrinsics.project(pos)
    cols = np.floor(xy[:, 0]).astype(int)
    assert pos.shape[0] > 1000
    assert not np.any((cols >= 30) & (cols < 34))  # a droplet crossing behind the pole is gone
    _, normal = patch_geometry()
    assert np.all(pos @ normal + 1.5 >= -1e-5)  # and none behind the ground


def test_any_frame_renders_alone_and_droplets_continue_across_frames(wood):
    geometry, normal = patch_geometry(plane_tilt_deg=10.0, materials={0: wood})
    settings = SplashSettings(lod=False)
    seq = SplashSimulator(geometry, 30.0, FPS, 0.5 / FPS, seed=9, settings=settings)
    tables = {}
    batches = {}
    for k in (10, 11, 12):
        batches[k], tables[k] = seq.droplets_for_exposure(k)
    alone = SplashSimulator(geometry, 30.0, FPS, 0.5 / FPS, seed=9, settings=settings)
    batch12, table12 = alone.droplets_for_exposure(12)
    np.testing.assert_array_equal(batch12.positions_cam_m, batches[12].positions_cam_m)
    np.testing.assert_array_equal(table12.event, tables[12].event)
    np.testing.assert_array_equal(table12.position_cam_m, tables[12].position_cam_m)
    # droplets born before frame 12 are still drawn in it
    assert np.any(tables[12].birth_frame < 12)
    # the same droplet in frames 11 and 12 is on one parabola
    ids11 = zip(tables[11].event, tables[11].droplet, strict=True)
    key11 = {(int(e), int(d)): i for i, (e, d) in enumerate(ids11)}
    pairs = [
        (key11[(int(e), int(d))], j)
        for j, (e, d) in enumerate(zip(tables[12].event, tables[12].droplet, strict=True))
        if (int(e), int(d)) in key11
    ]
    assert len(pairs) > 500
    i, j = np.array(pairs).T
    dt = (tables[12].time_s[j] - tables[11].time_s[i])[:, None]
    g = -G * geometry.up_cam
    predicted = tables[11].position_cam_m[i] + tables[11].velocity_m_s[i] * dt + 0.5 * g * dt**2
    np.testing.assert_allclose(tables[12].position_cam_m[j], predicted, atol=1e-9)
    # sub-frame samples: nothing before the impact, positions continuous along the exposure
    pos = batches[12].positions_cam_m
    finite = np.all(np.isfinite(pos), axis=-1)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=-1)[finite[1:] & finite[:-1]]
    assert step.max() < 0.5 / FPS / 8 * 6.0  # < 6 m/s x sub-frame step


def test_crowns_on_corona_materials_only_at_low_inclination(wood):
    assert wood.forms_corona
    flat, _ = patch_geometry(materials={0: wood})
    sim = SplashSimulator(flat, 50.0, FPS, 0.5 / FPS, seed=5)
    # ~60 impacts per frame on the patch, of which ~0.7 (the largest drops) form a crown big
    # enough to draw: 35-40 % of the exposures show one, and runs of 10 empty frames occur, so
    # take the first of frames 3-32 that does (a pure function of the seed and impact stream)
    crowns = next(c for c in map(sim.crowns_for_exposure, range(3, 33)) if c.n_triangles)
    assert crowns.n_triangles > 0 and crowns.n_subframes == 8
    assert np.all(crowns.opacity > 0) and np.all(crowns.weight > 0)
    vertices, radiance, alpha = crowns.sheets()  # what Renderer.render_triangles takes
    k = crowns.n_triangles
    assert vertices.shape == (k, 3, 3) and radiance.shape == (k, 3) and alpha.shape == (k,)
    np.testing.assert_allclose(alpha, crowns.opacity * crowns.weight / 8, rtol=1e-6)
    inclined, _ = patch_geometry(plane_tilt_deg=30.0, materials={0: wood})
    assert SplashSimulator(inclined, 50.0, FPS, 0.5 / FPS, seed=5).crowns_for_exposure(3).n_triangles == 0
    no_corona = simple_material("flat", 5.0, 2.0, forms_corona=False)
    flat2, _ = patch_geometry(materials={0: no_corona})
    assert SplashSimulator(flat2, 50.0, FPS, 0.5 / FPS, seed=5).crowns_for_exposure(3).n_triangles == 0
    off = SplashSimulator(flat, 50.0, FPS, 0.5 / FPS, seed=5, settings=SplashSettings(crowns=False))
    assert off.crowns_for_exposure(3).n_triangles == 0


def test_crowns_grow_linearly_to_the_scaled_crown_size(wood):
    from compositor.impacts._crowns import CROWN_CUSP_HEIGHT_FRACTION, TRIANGLES_PER_CROWN

    flat, normal = patch_geometry(materials={0: wood})
    sim = SplashSimulator(flat, 50.0, FPS, 0.5 / FPS, seed=5, settings=SplashSettings(lod=False))
    crowns = sim.crowns_for_exposure(3)
    imps = [sim.impacts_for_frame(f) for f in range(0, 5)]
    t = crowns.times_s
    verts = crowns.vertices_cam_m.reshape(-1, TRIANGLES_PER_CROWN, 3, 3).astype(np.float64)
    sub = crowns.subframe[::TRIANGLES_PER_CROWN]
    from compositor.impacts._crowns import CROWN_MIN_RADIUS_PX

    def drawn(imp):  # crowns whose full size reaches CROWN_MIN_RADIUS_PX on screen
        _, r = crown_size_m(wood, imp.drop_diameter_mm / 2000, imp.impact_speed_m_s)
        return flat.intrinsics.fx * r / imp.position_cam_m[:, 2] >= CROWN_MIN_RADIUS_PX

    assert 0 < np.mean(np.concatenate([drawn(i) for i in imps])) < 1  # both kinds occur here
    expected_live = sum(
        int(np.sum((t[s] - imp.time_s >= 0) & (t[s] - imp.time_s < imp.crown_life_s) & drawn(imp)))
        for imp in imps
        for s in range(t.size)
    )
    assert verts.shape[0] == expected_live
    # match each crown to its impact by its base centre and check its height
    base = verts[:, :, :, :].reshape(verts.shape[0], -1, 3)
    above = base @ normal
    heights = above.max(axis=1) - above.min(axis=1)  # rim tip above the base ring
    all_imp = {
        k: np.concatenate([getattr(i, k) for i in imps])
        for k in ("position_cam_m", "time_s", "crown_life_s", "drop_diameter_mm", "impact_speed_m_s")
    }
    for c in range(verts.shape[0]):
        centre = base[c].mean(axis=0)
        e = np.argmin(np.linalg.norm(all_imp["position_cam_m"] - centre, axis=1))
        scale = (t[sub[c]] - all_imp["time_s"][e]) / all_imp["crown_life_s"][e]
        h_full, _ = crown_size_m(wood, all_imp["drop_diameter_mm"][e] / 2000, all_imp["impact_speed_m_s"][e])
        # float32 vertices ~3 m from the camera carry ~2.4e-7 m of rounding
        np.testing.assert_allclose(heights[c], h_full * scale * (1 + CROWN_CUSP_HEIGHT_FRACTION), atol=1e-6)


def test_crown_sheets_reflect_as_a_water_film():
    """A crown triangle's opacity is the reflectance of a thin water slab, 2R / (1 + R): at
    normal incidence R = ((n - 1) / (n + 1))^2 (0.0204 for water, slab 0.0400), seen edge-on
    it reflects everything, and in between it grows with the angle (a see-through sheet with
    bright flanks, not a flat pale disc)."""
    from compositor.impacts._crowns import sheet_reflectance

    n = 1.333
    r0 = ((n - 1) / (n + 1)) ** 2
    far = 1e4  # a small triangle facing the camera straight on, far along the optical axis
    facing = np.array([[0.0, 0.0, far], [1e-3, 0.0, far], [0.0, 1e-3, far]])
    # the same triangle tilted about the x axis by 0..89.9 degrees
    angles = np.radians([0.0, 30.0, 60.0, 80.0, 89.9])
    tri = []
    for a in angles:
        c, s = np.cos(a), np.sin(a)
        rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        tri.append((facing - [0, 0, far]) @ rot.T + [0, 0, far])
    opacity = sheet_reflectance(np.array(tri))
    # 1e-5: the centroid is 1e-7 rad off the optical axis, float32 output
    assert opacity[0] == pytest.approx(2 * r0 / (1 + r0), abs=1e-5)
    assert np.all(np.diff(opacity) > 0) and opacity[-1] > 0.9
    assert sheet_reflectance(np.zeros((1, 3, 3)))[0] == 0.0  # a crown at age 0 has no area
