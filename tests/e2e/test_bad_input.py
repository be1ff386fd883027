"""Bad input gets one clear line, exit 2, no traceback, no output, inputs untouched (issue 7)."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
from e2e_helpers import rainify, write_exr, write_png


def _digest(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()
    }


@pytest.fixture()
def scene(small_street, tmp_path):
    """A private copy of the small street, so tests can break it."""
    for key in ("input", "depth", "mask", "materials", "env"):
        shutil.copy(small_street[key], tmp_path / small_street[key].name)
    return {k: tmp_path / small_street[k].name for k in ("input", "depth", "mask", "materials", "env")} | {
        "dir": tmp_path
    }


def _args(scene, **override):
    a = {
        "input": scene["input"],
        "--depth": scene["depth"],
        "--mask": scene["mask"],
        "--materials": scene["materials"],
        "--env": scene["env"],
        "-o": scene["dir"] / "out" / "rain.mp4",
    }
    a.update(override)
    out = [str(a.pop("input"))]
    for k, v in a.items():
        if v is not None:
            out += [k, str(v)]
    return out + ["--no-progress"]


def _assert_clean_failure(proc, *needles: str, outputs=()):
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    for out in outputs:
        assert not Path(out).exists(), f"{out} was left behind"


def _fail(scene, *needles, **override):
    before = _digest(scene["dir"])
    proc = rainify(*_args(scene, **override), check=False)
    out = override.get("-o", scene["dir"] / "out" / "rain.mp4")
    is_input = any(Path(out) == scene[k] for k in ("input", "depth", "mask", "materials", "env"))
    _assert_clean_failure(proc, *needles, outputs=[] if is_input else [out])
    assert _digest(scene["dir"]) == before, "an input was modified"
    return proc


def test_missing_video(scene):
    _fail(scene, "nope.mp4", input=scene["dir"] / "nope.mp4")


def test_empty_and_corrupt_video(scene):
    (scene["dir"] / "empty.mp4").write_bytes(b"")
    _fail(scene, "empty.mp4", input=scene["dir"] / "empty.mp4")
    (scene["dir"] / "corrupt.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 8)
    _fail(scene, "corrupt.mp4", input=scene["dir"] / "corrupt.mp4")


def test_sequence_matching_nothing(scene):
    _fail(scene, "none.####.png", input=scene["dir"] / "none.####.png")


def test_depth_of_another_resolution(scene):
    write_exr(scene["dir"] / "small.exr", np.full((10, 20), 3.0, np.float32), ["Z"])
    _fail(scene, "small.exr", "--resize-depth", **{"--depth": scene["dir"] / "small.exr"})


def test_depth_exr_without_a_depth_channel_lists_channels(scene):
    write_exr(scene["dir"] / "weird.exr", np.full((90, 160, 2), 3.0, np.float32), ["foo", "bar"])
    _fail(scene, "weird.exr", "foo", **{"--depth": scene["dir"] / "weird.exr"})


def test_16bit_png_depth_needs_a_scale(scene):
    import OpenImageIO as oiio

    write_png(scene["dir"] / "d16.png", np.full((90, 160), 1000, np.uint16), fmt=oiio.UINT16)
    _fail(scene, "d16.png", "--depth-scale", **{"--depth": scene["dir"] / "d16.png"})


def test_depth_with_no_surface_at_all(scene):
    write_exr(scene["dir"] / "nan.exr", np.full((90, 160), np.nan, np.float32), ["Z"])
    _fail(scene, "nan.exr", **{"--depth": scene["dir"] / "nan.exr"})


def test_mask_of_another_resolution(scene):
    write_png(scene["dir"] / "m.png", np.ones((10, 10), np.uint8))
    _fail(scene, "m.png", **{"--mask": scene["dir"] / "m.png"})


def test_labels_missing_from_the_material_map(scene):
    (scene["dir"] / "map.toml").write_text('[labels]\n1 = "asphalt"\n')
    _fail(scene, "mask.png", "not in the material map", **{"--materials": scene["dir"] / "map.toml"})


def test_unknown_material_suggests_the_nearest(scene):
    (scene["dir"] / "map.toml").write_text(
        "[labels]\n" + "\n".join(f'{i} = "none"' for i in range(10) if i != 3) + '\n3 = "brik"\n'
    )
    _fail(scene, "map.toml", "brick", **{"--materials": scene["dir"] / "map.toml"})


def test_material_map_that_does_not_parse(scene):
    (scene["dir"] / "map.toml").write_text('[labels]\n1 = "asphalt\n')
    _fail(scene, "map.toml", "line", **{"--materials": scene["dir"] / "map.toml"})


def test_envmap_not_latlong(scene):
    write_exr(scene["dir"] / "sq.exr", np.ones((16, 16, 3), np.float32), ["R", "G", "B"])
    _fail(scene, "sq.exr", "2:1", **{"--env": scene["dir"] / "sq.exr"})


def test_envmap_not_readable(scene):
    (scene["dir"] / "env.hdr").write_text("not an image")
    _fail(scene, "env.hdr", **{"--env": scene["dir"] / "env.hdr"})


@pytest.mark.parametrize(
    "flag, value, needle",
    [
        ("--rain-rate", "-5", "--rain-rate"),
        ("--rain-rate", "1e9", "--rain-rate"),
        ("--fov", "0", "--fov"),
        ("--wind", "900,0,0", "--wind"),
        ("--frames", "500-600", "outside"),
        ("--frames", "banana", "--frames"),
        ("--f-number", "0", "--f-number"),
        ("--focus-m", "-2", "--focus-m"),
    ],
)
def test_absurd_settings(scene, flag, value, needle):
    _fail(scene, needle, **{flag: value})


def test_output_equal_to_an_input_is_refused(scene):
    _fail(scene, "also an input", **{"-o": scene["input"]})


def test_output_folder_not_writable(scene, tmp_path):
    import os

    if os.geteuid() == 0:
        # root ignores permission bits; a path under a regular file can never be created
        target = scene["input"] / "sub" / "rain.mp4"
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = locked / "rain.mp4"
    _fail(scene, str(target.parent), **{"-o": target})
