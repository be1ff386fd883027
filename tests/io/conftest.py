"""Fixtures for the io tests: tiny clips made on the fly."""

from __future__ import annotations

from fractions import Fraction

import pytest
from io_helpers import make_clip


@pytest.fixture(scope="session")
def clip_with_audio(tmp_path_factory):
    """32x18, 8 frames, 24 fps H.264 (lossless) + AAC mono."""
    path = tmp_path_factory.mktemp("clips") / "clip.mp4"
    make_clip(path)
    return path


@pytest.fixture(scope="session")
def odd_clip(tmp_path_factory):
    """33x19, 8 frames at 24000/1001 fps, yuv444p, with AAC."""
    path = tmp_path_factory.mktemp("clips") / "odd.mp4"
    make_clip(path, width=33, height=19, fps=Fraction(24000, 1001))
    return path
