"""Property tests: the material-map and material-preset loaders give nothing but clean errors.

Arbitrary text (and arbitrary well-formed TOML) either loads or raises a RainifyError whose
message names the file; never another exception (issue 7).
"""

from __future__ import annotations

import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compositor.errors import RainifyError
from compositor.scene.materials import load_material_map
from compositor.splash import SplashMaterial, load_material

_SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

toml_scalars = st.one_of(
    st.integers(-5, 70000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(alphabet=string.ascii_letters + " #./_-", max_size=12),
)
toml_values = st.recursive(
    toml_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(
            st.sampled_from(
                [
                    "material",
                    "blend",
                    "beta",
                    "weights",
                    "bias",
                    "azimuthal_scale",
                    "velocity",
                    "mu_theta",
                    "x",
                ]
            ),
            inner,
            max_size=4,
        ),
    ),
    max_leaves=8,
)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"


def _check_clean(call, path, text):
    """Write ``text`` to ``path`` and load it: it loads, or fails with one line naming the file."""
    path.write_text(text, encoding="utf-8")
    try:
        call(path)
    except RainifyError as exc:
        message = str(exc)
        assert "\n" not in message
        assert str(path) in message or "--" in message
    # any other exception propagates and fails the test


@_SETTINGS
@given(text=st.text(max_size=200))
def test_material_map_arbitrary_text(tmp_path, text):
    _check_clean(load_material_map, tmp_path / "map.toml", text)


@_SETTINGS
@given(
    labels=st.dictionaries(
        st.one_of(st.integers(-3, 70000).map(str), st.text(max_size=4)), toml_values, max_size=5
    ),
    colors=st.dictionaries(st.text(alphabet="#0123456789abcdefxyz", max_size=8), toml_values, max_size=3),
)
def test_material_map_arbitrary_tables(tmp_path, labels, colors):
    lines = ["[labels]"] + [
        f'"{k}" = {_toml_value(v)}' for k, v in labels.items() if '"' not in k and "\\" not in k
    ]
    lines += ["[colors]"] + [f'"{k}" = {_toml_value(v)}' for k, v in colors.items()]
    _check_clean(load_material_map, tmp_path / "map.toml", "\n".join(lines) + "\n")


coefficient_lists = st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=12)


@_SETTINGS
@given(text=st.text(max_size=300))
def test_material_preset_arbitrary_text(tmp_path, text):
    _check_clean(load_material, tmp_path / "m.toml", text)


@_SETTINGS
@given(
    coefficients=st.dictionaries(
        st.sampled_from(
            ["mu_N", "sigma_N", "mu_v", "sigma_v", "mu_theta", "sigma_theta", "shape_theta", "extra"]
        ),
        coefficient_lists,
        max_size=8,
    ),
    crown=st.floats(allow_nan=True, allow_infinity=True),
)
def test_material_preset_arbitrary_coefficients(tmp_path, coefficients, crown):
    wood = load_material("wood")
    lines = [
        'name = "x"',
        f'category = "{wood.category}"',
        f"crown_height_mm = {_toml_value(crown)}",
        "crown_radius_mm = 2.0",
        "forms_corona = false",
        'provenance = "property test"',
        "[coefficients]",
    ]
    lines += [f"{k} = {_toml_value(v)}" for k, v in coefficients.items()]
    _check_clean(load_material, tmp_path / "m.toml", "\n".join(lines) + "\n")


def test_a_valid_preset_still_loads(tmp_path):
    path = tmp_path / "wood_copy.toml"
    load_material("wood").save(path)
    assert SplashMaterial.load(path) == load_material("wood")


@pytest.mark.parametrize("bad", ["", "[labels]\n", "[labels]\n1 = 3\n", "[other]\nx = 1\n", "\x00\x01"])
def test_material_map_examples(tmp_path, bad):
    path = tmp_path / "map.toml"
    path.write_bytes(bad.encode("utf-8", "surrogatepass"))
    with pytest.raises(RainifyError, match="map.toml"):
        load_material_map(path)
