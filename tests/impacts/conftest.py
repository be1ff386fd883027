"""Fixtures of the splash-stage tests (helpers live in impacts_helpers.py)."""

from __future__ import annotations

import pytest
from impacts_helpers import simple_material


@pytest.fixture
def wood_like():
    return simple_material("woodish", 17.02, 6.08)


@pytest.fixture
def plastic_like():
    return simple_material("plasticish", 2.57, 1.73)
