"""sim test fixtures; the hand-made worlds live in `sim_worlds_fixtures`."""

from __future__ import annotations

import pytest
from sim_worlds_fixtures import box_world


@pytest.fixture
def make_box_world():
    return box_world
