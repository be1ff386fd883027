"""SplashSettings validation and the drips file (``--drips drips.toml``)."""

from __future__ import annotations

import pytest

from compositor.errors import InputError, SettingsError
from compositor.impacts import Drip, SplashSettings, load_drips


def test_settings_defaults_and_validation():
    s = SplashSettings()
    assert s.density_scale == 1.0 and s.subframes >= 1 and s.lod and s.crowns
    with pytest.raises(SettingsError, match="density_scale"):
        SplashSettings(density_scale=-1.0)
    with pytest.raises(SettingsError, match="subframes"):
        SplashSettings(subframes=0)
    with pytest.raises(SettingsError, match="max_droplet_age_s"):
        SplashSettings(max_droplet_age_s=float("nan"))
    with pytest.raises(SettingsError, match="lod_min_keep_fraction"):
        SplashSettings(lod_min_keep_fraction=0.0)


def test_load_drips_reads_every_field(tmp_path):
    path = tmp_path / "drips.toml"
    path.write_text(
        "[[drip]]\npixel = [12.5, 30]\nfall_height_m = 2.5\nrate_hz = 3\n\n"
        "[[drip]]\nx = 4\ny = 5\nfall_height_m = 0.4\nrate_hz = 0.5\n"
        'drop_diameter_mm = 3.2\nmaterial = "metal"\n'
    )
    drips = load_drips(path)
    assert drips == [
        Drip((12.5, 30.0), 2.5, 3.0, 4.0, None),
        Drip((4.0, 5.0), 0.4, 0.5, 3.2, "metal"),
    ]


@pytest.mark.parametrize(
    "text, field",
    [
        ("[[drip]]\npixel = [1, 2]\nrate_hz = 3\n", "fall_height_m"),
        ("[[drip]]\npixel = [1, 2]\nfall_height_m = 1\nrate_hz = -3\n", "rate_hz"),
        ("[[drip]]\npixel = [1]\nfall_height_m = 1\nrate_hz = 3\n", "pixel"),
        ("[[drip]]\npixel = [1, 2]\nfall_height_m = 1\nrate_hz = 3\ncolour = 1\n", "colour"),
        ('[[drip]]\npixel = [1, 2]\nfall_height_m = "high"\nrate_hz = 3\n', "fall_height_m"),
        ("[[drip]]\npixel = [1, 2]\nfall_height_m = 1\nrate_hz = 3\nmaterial = 7\n", "material"),
        ("drip = 3\n", "drip"),
        ("[[drip]\n", "TOML"),
    ],
)
def test_load_drips_errors_name_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad_drips.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_drips(path)
    message = str(info.value)
    assert str(path) in message and field in message and "\n" not in message


def test_load_drips_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_drips(tmp_path / "nope.toml")
