"""Property tests (hypothesis): patterns and transfer functions never misbehave."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from compositor.errors import SettingsError
from compositor.io import is_pattern, linear_to_srgb, parse_pattern, srgb_to_linear
from compositor.io._transfer import decode_integers, encode_integers

_name_chars = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="/\x00"),
    max_size=20,
)


@settings(max_examples=100, deadline=None)
@given(_name_chars)
def test_any_name_either_parses_or_is_a_clean_settings_error(name):
    try:
        pattern = parse_pattern(name)
    except SettingsError as exc:
        assert "\n" not in str(exc)
        return
    assert is_pattern(name)
    assert pattern.padding >= 1


@settings(max_examples=100, deadline=None)
@given(
    prefix=st.text(alphabet="abc._-", max_size=6),
    suffix=st.sampled_from([".exr", ".png", "_v2.jpg", ".tif"]),
    token=st.sampled_from(["#", "##", "####", "@", "@@@", "%d", "%04d", "%06d"]),
    frame=st.integers(min_value=-99999, max_value=10**7),
)
def test_formatted_frame_names_parse_back_to_their_number(prefix, suffix, token, frame):
    pattern = parse_pattern(os.path.join("shots", prefix + token + suffix))
    path = pattern.format(frame)
    assert pattern.matches(path)
    assert pattern.frame_of_name(os.path.basename(path)) == frame


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(min_value=-4.0, max_value=64.0, width=32), min_size=1, max_size=50))
def test_srgb_roundtrip_and_8_bit_codes_stay_in_range(values):
    x = np.array(values, np.float32)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(x)), x, rtol=2e-5, atol=1e-6)
    codes = encode_integers(x, "srgb", np.uint8)
    assert codes.dtype == np.uint8
    back = decode_integers(codes, "srgb")
    inside = (x >= 0) & (x <= 1)
    # one 8-bit code is at most ~1.6 % of the value above black
    assert np.all(np.abs(back[inside] - x[inside]) <= 0.0165 * x[inside] + 2e-4)
