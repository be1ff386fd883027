"""RenderJob validation, job-file mapping and the pixel hash."""

import pytest

from compositor.errors import SettingsError
from compositor.settings import RenderJob

BASE = {"input": "in.mp4", "depth": "d.exr", "output": "out.mp4"}


def test_round_trip_through_dict():
    job = RenderJob.from_dict({**BASE, "rain_rate": 25, "wind": [1, 0, 0.5], "no_splashes": True})
    again = RenderJob.from_dict(job.to_dict())
    assert again == job
    assert job.splashes is False and job.wind == (1.0, 0.0, 0.5)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"rain_rate": -1.0}, "--rain-rate"),
        ({"rain_rate": 1e6}, "--rain-rate"),
        ({"fov": 0.0}, "--fov"),
        ({"fov": 200.0}, "--fov"),
        ({"wind": (500.0, 0.0, 0.0)}, "--wind"),
        ({"shutter": 0.0}, "--shutter"),
        ({"seed": -3}, "--seed"),
        ({"near": 5.0, "far": 1.0}, "--far"),
        ({"up": (0.0, -1.0, 0.0), "pitch": 10.0}, "--up or --pitch"),
    ],
)
def test_absurd_settings_are_refused(changes, message):
    with pytest.raises(SettingsError, match=message):
        RenderJob(**BASE, **changes)


def test_unknown_and_mistyped_keys_name_the_file():
    with pytest.raises(
        SettingsError, match=r"job.toml: unknown key 'rain_rat' \(did you mean 'rain_rate'\?\)"
    ):
        RenderJob.from_dict({**BASE, "rain_rat": 3}, "job.toml")
    with pytest.raises(SettingsError, match="job.toml: key 'seed' must be an integer"):
        RenderJob.from_dict({**BASE, "seed": "x"}, "job.toml")
    with pytest.raises(SettingsError, match="missing required key 'depth'"):
        RenderJob.from_dict({"input": "a", "output": "b"}, "job.toml")


def test_pixel_hash_ignores_outputs_but_not_settings():
    a = RenderJob(**BASE)
    assert a.pixel_hash() == a.replace(output="elsewhere.mp4", progress=False).pixel_hash()
    assert a.pixel_hash() != a.replace(seed=1).pixel_hash()
    assert a.pixel_hash() != a.replace(rain_rate=50.0).pixel_hash()
