"""Fixtures of the end-to-end tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from e2e_helpers import make_small_street


@pytest.fixture(scope="session")
def small_street(tmp_path_factory) -> dict[str, Path]:
    """The sample street at 160x90, 6 frames, with audio."""
    return make_small_street(tmp_path_factory.mktemp("street"))
