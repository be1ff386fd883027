"""Frame specs: the farm grammar, clean errors, chunking, range checks."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from compositor.errors import SettingsError
from compositor.farm.framespec import (
    MAX_FRAMES_PER_SPEC,
    check_frames_in_range,
    chunk_frames,
    format_frame_spec,
    parse_frame_spec,
)


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("1-100", list(range(1, 101))),
        ("1001-1100x2", list(range(1001, 1101, 2))),
        ("1-10,20-30", list(range(1, 11)) + list(range(20, 31))),
        ("7", [7]),
        ("0", [0]),
        ("-3--1", [-3, -2, -1]),
        ("10-1", list(range(1, 11))),  # reversed range: same frames, ascending
        ("5,3,3,1", [1, 3, 5]),  # repeats collapse, order does not matter
        (" 1 - 4 ", [1, 2, 3, 4]),
        ("1-10y3", [2, 3, 5, 6, 8, 9]),  # fileseq: the frames 1-10x3 leaves out
    ],
)
def test_parse_farm_specs(spec, expected):
    assert parse_frame_spec(spec) == expected


@pytest.mark.parametrize(
    "spec",
    [
        "",
        "   ",
        "abc",
        "1-",
        "-",
        "1x2",
        "1-10x0",
        "1-10x-2",
        "1,,2",
        "1.5",
        "1-10#",
        "1-10@",
        "1-10x",
        "--1",
        "1;2",
        "1-1y1",
        f"1-{MAX_FRAMES_PER_SPEC + 1}",
        "1-99999999999999999999",
    ],
)
def test_garbage_is_a_one_line_settings_error(spec):
    with pytest.raises(SettingsError) as info:
        parse_frame_spec(spec)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("--frames")


def test_non_string_is_refused():
    with pytest.raises(SettingsError):
        parse_frame_spec(12)  # type: ignore[arg-type]


def test_format_round_trips_and_compresses():
    frames = [1, 2, 3, 5, 7, 9, 20]
    text = format_frame_spec(frames)
    assert parse_frame_spec(text) == frames
    assert text == "1-3,5-9x2,20"
    with pytest.raises(SettingsError):
        format_frame_spec([])


@given(st.sets(st.integers(min_value=-5000, max_value=5000), min_size=1, max_size=60))
@settings(max_examples=150, deadline=None)
def test_format_parse_round_trip_property(frames):
    assert parse_frame_spec(format_frame_spec(frames)) == sorted(frames)


@given(st.text(max_size=40))
@settings(max_examples=400, deadline=None)
def test_arbitrary_text_gives_a_clean_error_or_a_valid_list(text):
    try:
        frames = parse_frame_spec(text)
    except SettingsError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(frames, list) and frames
    assert all(type(f) is int for f in frames)
    assert frames == sorted(set(frames))
    assert len(frames) <= MAX_FRAMES_PER_SPEC


@given(st.text(alphabet="0123456789-,xy: ", max_size=30))
@settings(max_examples=400, deadline=None)
def test_spec_alphabet_gives_a_clean_error_or_a_valid_list(text):
    # The grammar's own characters reach fileseq; still nothing but SettingsError escapes.
    try:
        frames = parse_frame_spec(text)
    except SettingsError as exc:
        assert "\n" not in str(exc)
        return
    assert frames == sorted(set(frames)) and all(type(f) is int for f in frames)


def test_chunks_cover_the_frames_in_order():
    frames = parse_frame_spec("1-10,20-22")
    chunks = chunk_frames(frames, 4)
    assert chunks == [[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 20, 21], [22]]
    assert [f for c in chunks for f in c] == frames
    assert chunk_frames(frames, 100) == [frames]
    assert chunk_frames([], 3) == []


@given(st.sets(st.integers(-100, 100), max_size=50), st.integers(1, 20))
@settings(max_examples=100, deadline=None)
def test_chunk_property(frames, size):
    chunks = chunk_frames(list(frames), size)
    assert [f for c in chunks for f in c] == sorted(frames)
    assert all(1 <= len(c) <= size for c in chunks)
    assert all(len(c) == size for c in chunks[:-1])


@pytest.mark.parametrize("size", [0, -1, 1.5, True, "2"])
def test_bad_chunk_size(size):
    with pytest.raises(SettingsError, match="--chunk"):
        chunk_frames([1, 2, 3], size)


def test_frames_outside_the_input_are_named():
    check_frames_in_range([2, 3], range(1, 9))
    with pytest.raises(SettingsError) as info:
        check_frames_in_range([0, 7, 9, 10], range(1, 9), source="plate.mp4")
    assert str(info.value) == "plate.mp4: frames 0,9-10 requested, outside the input's frames 1-8"
    with pytest.raises(SettingsError, match="which has no frames"):
        check_frames_in_range([1], [], source="empty")
