"""Planning test fixtures; make ``tests/strategies.py`` and ``planning_helpers`` importable."""

import sys
from pathlib import Path

_TESTS = str(Path(__file__).resolve().parents[1])
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

import pytest  # noqa: E402

from sarplanner.core import Grid, gaussian_prior  # noqa: E402

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)


@pytest.fixture
def grid():
    """The paper's 4 km x 4 km area on 40 m cells (100 x 100): small enough for fast tests."""
    return Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=4000, cell_m=40)


@pytest.fixture
def prior(grid):
    return gaussian_prior(grid, east_m=0, north_m=0, sigma_m=500)
