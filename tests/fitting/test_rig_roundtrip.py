"""The virtual light-sheet rig and the measurement: model → video → droplets (EGSR07 §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compositor.errors import InputError
from compositor.splash import load_material
from compositor.splash.measure import measure_frames, read_frames
from compositor.splash.rig import (
    LightSheetRig,
    droplet_kinematics,
    load_rig,
    sample_rows,
    sheet_crossing,
    simulate_lightsheet,
    write_frames,
)

ALPHA_DEG = 20.0


@pytest.fixture(scope="module")
def wood():
    return load_material("wood")


@pytest.fixture(scope="module")
def video(wood):
    # The paper's camera: 640x480 at 60 fps (EGSR07 §4.2).
    return simulate_lightsheet(wood, ALPHA_DEG, 3, np.random.default_rng(11), LightSheetRig())


@pytest.fixture(scope="module")
def measured(video, tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "lightsheet.mp4"
    write_frames(video.frames, path, video.rig.fps)
    frames = read_frames(path)
    return frames, measure_frames(frames, video.rig, ALPHA_DEG, source=path)


def match(video, meas):
    """Pair each visible droplet with the nearest measured one of its event (≤ 3 px, ±1.5 frames)."""
    tr, ex = video.truth, meas.extra
    pairs = []
    for i in range(tr["event"].size):
        sel = np.flatnonzero(
            (meas.rows.event == tr["event"][i]) & (np.abs(ex["frame"] - tr["frame"][i]) <= 1.5)
        )
        if sel.size == 0:
            continue
        d = np.hypot(ex["u_px"][sel] - tr["u_px"][i], ex["v_px"][sel] - tr["v_px"][i])
        if d.min() <= 3.0:
            pairs.append((i, int(sel[np.argmin(d)])))
    return pairs


def within_quantisation(meas, j, speed_m_s, theta_deg, rig) -> bool:
    """Whether (speed, theta) lies in what rho ± 1 px and n_f - n_i ± 1 frame allow."""
    ex = meas.extra
    dn = ex["frame"][j] - ex["impact_frame"][j]
    rho = np.linspace(ex["rho_px"][j] - 1.0, ex["rho_px"][j] + 1.0, 9)
    t = np.linspace(max(dn - 1.0, 1e-3), dn + 1.0, 81) / rig.fps
    r, tt = np.meshgrid(rho, t)
    s, th = droplet_kinematics(r, tt, rig)
    return bool(s.min() <= speed_m_s <= s.max() and th.min() <= theta_deg <= th.max())


def test_sheet_crossing_solves_egsr07_eq1():
    v = np.array([[1.0, 0.5, 1.2], [0.3, -0.2, -0.1]])
    h = 0.02
    t, x, y, vz = sheet_crossing(v, h)
    np.testing.assert_allclose(0.5 * 9.81 * t**2 - v[:, 2] * t, h, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(x, y), np.hypot(v[:, 0], v[:, 1]) * t)
    np.testing.assert_allclose(vz, v[:, 2] - 9.81 * t)
    # ... and the paper's reduction inverts it exactly.
    rig = LightSheetRig(sheet_depth_m=h)
    speed, theta = droplet_kinematics(np.hypot(x, y) / rig.metres_per_px, t, rig)
    np.testing.assert_allclose(speed, np.linalg.norm(v, axis=1), rtol=1e-12)
    np.testing.assert_allclose(theta, np.degrees(np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1]))))


def test_video_is_lossless_and_deterministic(video, measured, wood):
    frames, _ = measured
    assert frames.shape == (video.frames.shape[0], 480, 640)
    assert np.array_equal(frames, video.frames)
    again = simulate_lightsheet(wood, ALPHA_DEG, 3, np.random.default_rng(11), LightSheetRig())
    assert np.array_equal(again.frames, video.frames)


def test_one_sided_sheet(video):
    # Only the y > 0 half is lit: about half the droplets are unlit, none of them visible.
    assert 0.35 < video.n_unlit / video.n_sampled < 0.65
    assert np.all((video.truth["phi_deg"] >= 0) & (video.truth["phi_deg"] <= 180))


def test_impacts_are_detected(video, measured):
    _, meas = measured
    np.testing.assert_array_equal(meas.impact_frame, video.impact_frame)
    np.testing.assert_allclose(meas.impact_centre_px, [video.impact_centre_px] * 3, atol=0.1)


def test_droplet_counts_within_a_few_percent_and_overlaps_reported(video, measured):
    _, meas = measured
    for e in range(3):
        true_n = int(np.sum(video.truth["event"] == e))
        got = int(np.sum(meas.rows.event == e))
        assert abs(got - true_n) <= max(2, 0.03 * true_n), (e, got, true_n)
    true_splits = int(np.sum(video.truth["n_frames"] > 1))
    assert true_splits > 0 and 0.6 * true_splits <= meas.n_split <= 1.1 * true_splits
    assert meas.n_merged + meas.n_merged_unresolved > 0
    text = "\n".join(meas.summary_lines())
    assert "split" in text and "merged" in text


def test_per_droplet_errors_within_pixel_and_frame_quantisation(video, measured):
    _, meas = measured
    pairs = match(video, meas)
    assert len(pairs) >= 0.97 * video.truth["event"].size
    flags = meas.extra["flags"]
    ok = {"clean": [], "overlap": []}
    for i, j in pairs:
        theta = video.truth["theta_deg"][i]
        theta = 180.0 - theta if theta > 90.0 else theta  # past-vertical launches look mirrored
        inside = within_quantisation(meas, j, video.truth["speed_m_s"][i], theta, video.rig)
        ok["overlap" if flags[j].startswith("merged") else "clean"].append(inside)
    # Isolated and split dots: within the +-1 px, +-1 frame box (a dot whose neighbour was
    # too close to be flagged may leave it: allow 1 %). Merged dots are reported; most are fine.
    assert np.mean(ok["clean"]) >= 0.99, np.mean(ok["clean"])
    assert np.mean(ok["overlap"]) >= 0.8, np.mean(ok["overlap"])


def test_quantisation_check_fails_for_a_speed_off_by_5_percent(video, measured):
    _, meas = measured
    pairs = match(video, meas)
    far = [
        (i, j)
        for i, j in pairs
        if meas.extra["flags"][j] == "" and meas.extra["frame"][j] - meas.extra["impact_frame"][j] >= 12
    ]
    assert far
    hits = [
        within_quantisation(
            meas, j, 1.05 * video.truth["speed_m_s"][i], video.truth["theta_deg"][i], video.rig
        )
        for i, j in far
    ]
    assert np.mean(hits) < 0.5


def test_image_sequence_and_given_impacts(video, tmp_path):
    pattern = tmp_path / "ls.####.png"
    short = video.frames[: video.impact_frame[1]]
    files = write_frames(short, pattern, 60.0)
    assert len(files) == short.shape[0] and files[0].name == "ls.0000.png"
    frames = read_frames(pattern)
    assert np.array_equal(frames, short)
    rig = LightSheetRig(impact_frame=(int(video.impact_frame[0]),), impact_centre_px=video.impact_centre_px)
    meas = measure_frames(frames, rig, ALPHA_DEG)
    true_n = int(np.sum(video.truth["event"] == 0))
    assert abs(meas.rows.n_droplets - true_n) <= max(2, 0.03 * true_n)


def test_rig_file_round_trip_and_missing_fields(tmp_path):
    rig = LightSheetRig(focal_px=500.0, impact_frame=(4, 50), impact_centre_px=(300.5, 400.0))
    path = rig.save(tmp_path / "rig.toml")
    assert load_rig(path) == rig
    text = path.read_text().replace("sheet_depth_m", "# sheet_depth_m")
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(InputError, match=r"bad\.toml.*sheet_depth_m"):
        load_rig(tmp_path / "bad.toml")


def test_sample_rows_keep_the_measured_half_and_empty_events(wood):
    rows = sample_rows(wood, [0.0, 30.0], 4, np.random.default_rng(2))
    assert rows.n_events == 8
    assert np.all((rows.phi_deg >= 0) & (rows.phi_deg <= 180))
    assert set(np.unique(rows.alpha_deg)) == {0.0, 30.0}
    # Head-on wood: 17.02 droplets per 20° sector, 9 sectors on the half.
    head_on = rows.alpha_deg == 0.0
    assert abs(head_on.sum() / 4 - 9 * 17.02) < 4 * math.sqrt(9 * 6.08**2 / 4)


def test_video_to_material(wood):
    """The whole apparatus: films at two inclinations → measure → fit (EGSR07 §4–5)."""
    from compositor.splash.fit import concat_rows, fit_material

    parts = []
    for k, alpha in enumerate((0.0, 30.0)):
        vid = simulate_lightsheet(wood, alpha, 3, np.random.default_rng(100 + k))
        parts.append(measure_frames(vid.frames, vid.rig, alpha).rows)
    result = fit_material(concat_rows(parts), "wood_from_video", "rough")
    head_on = result.material.head_on()
    # Three splashes per inclination: the head-on speed to a few percent, the count to ~15 %
    # (droplets leaving the 640x480 frame are lost, as in the paper's rig).
    assert head_on["mu_v"] == pytest.approx(wood.head_on()["mu_v"], rel=0.05)
    assert head_on["mu_N"] == pytest.approx(wood.head_on()["mu_N"], rel=0.15)
    assert head_on["mu_theta"] == pytest.approx(wood.head_on()["mu_theta"], rel=0.1)


@pytest.mark.parametrize(
    ("token", "first_name"), [("####", "s.0000.png"), ("%03d", "s.000.png"), ("@", "s.0.png")]
)
def test_rig_frames_use_the_one_sequence_parser(tmp_path, token, first_name):
    """The rig writes and the measurement reads a sequence as compositor.io names it."""
    from compositor.io import parse_pattern

    frames = np.random.default_rng(3).integers(0, 256, (11, 8, 12), dtype=np.uint8)
    pattern = tmp_path / f"s.{token}.png"
    files = write_frames(frames, pattern, 60.0)
    assert files[0].name == first_name
    assert [str(f) for f in files] == [parse_pattern(pattern).format(n) for n in range(11)]
    # a frame of another padding beside it is another sequence, not frame 99 of this one
    (tmp_path / "s.00099.png").write_bytes(files[0].read_bytes())
    assert np.array_equal(read_frames(pattern), frames)


def test_dots_are_8_connected_components_with_weighted_centroids():
    """Hand-made frames: a diagonal pair is one dot (8-connectivity), a lone pixel is below
    min_dot_area_px, and each centroid is the intensity-weighted mean of pixel centres."""
    from compositor.splash.measure import detect_dots

    frames = np.full((20, 24, 32), 10, np.uint8)  # 20 frames: the median background is 10
    f = frames[5]
    f[4, 4], f[5, 5] = 110, 210  # diagonal neighbours: one component of 2 px
    f[12, 20:22] = 60  # a horizontal pair, 50 above the background each
    f[18, 2] = 250  # a single pixel: area 1 < min_dot_area_px = 2
    dots = detect_dots(frames)
    assert np.all(dots.frame == 5) and dots.frame.size == 2
    order = np.argsort(dots.v_px)
    u, v, flux = dots.u_px[order], dots.v_px[order], dots.flux[order]
    np.testing.assert_allclose(flux, [300.0, 100.0])
    # (4.5, 4.5) weighted 100, (5.5, 5.5) weighted 200; float32 differences, so rtol 1e-6
    np.testing.assert_allclose([u[0], v[0]], [(4.5 * 100 + 5.5 * 200) / 300] * 2, rtol=1e-6)
    np.testing.assert_allclose([u[1], v[1]], [21.0, 12.5], rtol=1e-6)
