"""Shared Hypothesis strategies for sarplanner's tests: grids, poses, vehicles, sensors, beliefs.

Import from any test module (``tests/`` is put on ``sys.path`` by the test conftests)::

    from strategies import grids, beliefs, poses_on, sensors

The strategies draw values a real mission could contain (cells of metres to tens of metres,
altitudes of tens to hundreds of metres, speeds of a multicopter to a fast fixed wing) and keep
arrays small so that property tests stay fast. Strategies that depend on a grid take it as an
argument (``poses_on(grid)``, ``beliefs(grid)``) and are combined with ``st.data()`` or
``flatmap``; ``grids_and_beliefs()`` is the common pair.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sarplanner.core.belief import Belief
from sarplanner.core.grid import Grid
from sarplanner.core.motion import StationaryMotion, WindDriftMotion
from sarplanner.core.sensor import RangeDetectionSensor
from sarplanner.core.vehicle import ConstantSpeedVehicle, Pose

__all__ = [
    "angles_rad", "beliefs", "grids", "grids_and_beliefs", "headings_rad", "motions",
    "points_on", "poses", "poses_on", "sensors", "turn_rates", "vehicles", "wind_drifts",
]


def _finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def headings_rad() -> st.SearchStrategy[float]:
    """Headings (CCW from east), including values outside [-pi, pi] that wrap."""
    return _finite(-4.0 * math.pi, 4.0 * math.pi)


def angles_rad() -> st.SearchStrategy[float]:
    """Angles in [-pi, pi]."""
    return _finite(-math.pi, math.pi)


@st.composite
def grids(draw, *, min_cells: int = 4, max_cells: int = 48, min_cell_m: float = 5.0,
          max_cell_m: float = 100.0) -> Grid:
    """Grids of ``min_cells``..``max_cells`` cells a side, anywhere within 5 km of the datum."""
    cell = draw(_finite(min_cell_m, max_cell_m))
    nx = draw(st.integers(min_cells, max_cells))
    ny = draw(st.integers(min_cells, max_cells))
    west = draw(_finite(-5000.0, 5000.0))
    south = draw(_finite(-5000.0, 5000.0))
    return Grid(west_m=west, south_m=south, cell_m=cell, nx=nx, ny=ny)


def points_on(grid: Grid, *, margin_m: float = 0.0) -> st.SearchStrategy[tuple[float, float]]:
    """(east_m, north_m) points over the grid, extended by ``margin_m`` on every side."""
    return st.tuples(_finite(grid.west_m - margin_m, grid.east_m + margin_m),
                     _finite(grid.south_m - margin_m, grid.north_m + margin_m))


def poses(*, min_alt_m: float = 20.0, max_alt_m: float = 1000.0, extent_m: float = 10_000.0
          ) -> st.SearchStrategy[Pose]:
    """Poses anywhere in a square of half-side ``extent_m`` around the datum."""
    return st.builds(lambda e, n, h, a: Pose(east_m=e, north_m=n, heading_rad=h, alt_m=a),
                     _finite(-extent_m, extent_m), _finite(-extent_m, extent_m), headings_rad(),
                     _finite(min_alt_m, max_alt_m))


def poses_on(grid: Grid, *, margin_m: float = 0.0, min_alt_m: float = 20.0,
             max_alt_m: float = 1000.0) -> st.SearchStrategy[Pose]:
    """Poses over the grid (plus ``margin_m``), at altitudes in [min_alt_m, max_alt_m]."""
    return st.builds(lambda en, h, a: Pose(east_m=en[0], north_m=en[1], heading_rad=h, alt_m=a),
                     points_on(grid, margin_m=margin_m), headings_rad(), _finite(min_alt_m, max_alt_m))


def vehicles() -> st.SearchStrategy[ConstantSpeedVehicle]:
    """Constant-speed vehicles from a slow multicopter to a fast fixed wing."""
    return st.builds(lambda v, u: ConstantSpeedVehicle(speed_m_s=v, max_turn_rate_rad_s=u),
                     _finite(1.0, 100.0), _finite(0.0, 2.0))


def turn_rates(max_abs: float = 3.0) -> st.SearchStrategy[float]:
    """Heading rates (rad/s), including exact zero and values beyond typical u_max."""
    return st.one_of(st.just(0.0), _finite(-max_abs, max_abs), _finite(-1e-9, 1e-9))


@st.composite
def sensors(draw, *, max_p_std: float = 1.0, same_alphas: bool = False) -> RangeDetectionSensor:
    """Eq. 20 sensors around the paper's parameters (P_std, d_std, alpha, truncation).

    With ``same_alphas`` (as in the paper, alpha = alpha_std) P_D <= P_std at every slant
    distance d >= d_std, so a sensor flying at or above d_std never detects with certainty.
    """
    d_std = draw(_finite(50.0, 800.0))
    alpha = draw(_finite(0.0, 3.0)) / d_std
    alpha_std = alpha if same_alphas else draw(
        st.one_of(st.just(alpha), _finite(0.0, 3.0).map(lambda x: x / d_std)))
    return RangeDetectionSensor(
        p_std=draw(_finite(0.05, max_p_std)),
        d_std_m=d_std,
        alpha_per_m=alpha,
        alpha_std_per_m=alpha_std,
        max_ground_range_m=draw(st.one_of(st.none(), _finite(10.0, 2000.0))),
        min_p_detect=draw(st.sampled_from([1e-6, 1e-4, 1e-3, 1e-2])),
    )


def wind_drifts(*, max_nodes: int = 16) -> st.SearchStrategy[WindDriftMotion]:
    """Eq. 19 drift models with small quadratures (fast kernels)."""
    return st.builds(
        lambda a, b, vmax, mu, sig, f, ns, nd: WindDriftMotion(
            a=a, b=b, v_max_m_s=vmax, mean_direction_rad=mu, sigma_direction_rad=sig,
            drift_factor=f, n_speed=ns, n_direction=nd),
        _finite(1.0, 8.0), _finite(1.0, 8.0), _finite(1.0, 60.0), angles_rad(),
        _finite(0.05, math.pi), _finite(0.0, 1.0), st.integers(4, max_nodes),
        st.integers(4, max_nodes))


def motions() -> st.SearchStrategy[StationaryMotion | WindDriftMotion]:
    """Every motion model variant."""
    return st.one_of(st.just(StationaryMotion()), wind_drifts())


@st.composite
def beliefs(draw, grid: Grid, *, outside_mass: bool = True) -> Belief:
    """Beliefs on ``grid`` with ``pdf.sum() + outside_mass == 1``: a point mass, a Gaussian blob,
    dense or sparse random masses (small grids: drawn cell by cell, so they shrink well), and
    optionally some mass already off the grid."""
    kind = draw(st.sampled_from(["point", "blob", "random", "sparse"]))
    if kind == "point":
        raw = np.zeros(grid.shape)
        raw[draw(st.integers(0, grid.ny - 1)), draw(st.integers(0, grid.nx - 1))] = 1.0
    elif kind == "blob":
        cy, cx = draw(_finite(-0.5, grid.ny - 0.5)), draw(_finite(-0.5, grid.nx - 0.5))
        sy, sx = draw(_finite(0.3, grid.ny)), draw(_finite(0.3, grid.nx))
        iy, ix = np.mgrid[0:grid.ny, 0:grid.nx]
        raw = np.exp(-0.5 * (((iy - cy) / sy) ** 2 + ((ix - cx) / sx) ** 2))
    elif grid.nx * grid.ny <= 64:
        elements = _finite(0.0, 1.0)
        if kind == "sparse":
            elements = st.one_of(st.just(0.0), elements)
        raw = draw(hnp.arrays(np.float64, grid.shape, elements=elements))
    else:  # large random arrays are generated from a seed, for speed
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        raw = rng.random(grid.shape)
        if kind == "sparse":
            raw[rng.random(grid.shape) < draw(_finite(0.0, 0.99))] = 0.0
    if not raw.sum() > 1e-3:
        raw[draw(st.integers(0, grid.ny - 1)), draw(st.integers(0, grid.nx - 1))] = 1.0
    belief = Belief.from_density(grid, raw)
    if outside_mass:
        off = draw(st.one_of(st.just(0.0), _finite(0.0, 0.5)))
        if off > 0.0:
            belief = Belief(grid=grid, pdf=belief.pdf * (1.0 - off), outside_mass=off)
    return belief


def grids_and_beliefs(**grid_kwargs) -> st.SearchStrategy[tuple[Grid, Belief]]:
    """A grid and a belief on it."""
    return grids(**grid_kwargs).flatmap(lambda g: st.tuples(st.just(g), beliefs(g)))
