"""What an operator tells a running search, as updates of the belief (issue 15).

- ``Sighting``: someone reports the target at (east, north), their position error a Gaussian of
  ``sigma_m``, the report true with probability ``reliability`` r (else a false report, equally
  likely from anywhere on the grid). Its likelihood per cell x is

      L(x) = r * n * G(x) + (1 - r)

  with G(x) the mass of N(pos, sigma^2) in cell x (normalised per cell: exact, by the normal CDF,
  however small sigma is) and n the number of cells (a false report's mass per cell is 1/n, and L
  is divided by it). Off the grid, and far from the position, L = 1 - r.
- ``ClearedArea``: another asset searched a polygon with probability of detection ``pod`` and
  did not find the target: L(x) = 1 - pod for the cells whose centre is inside the polygon, 1
  elsewhere (the negative information of eq. 3 for a sensor that saw nothing).
- ``Datum``: a new last known position: the belief becomes (1 - w) b + w G, G the Gaussian's cell
  masses (w = 1 resets the prior; what the Gaussian puts off the grid joins the off-grid mass).

Sightings and cleared areas go through ``belief.update`` (the one Bayes update, eqs. 3-4); a
datum is not a likelihood but a mixture, so it is the one other operation. Neither ``reliability``
nor ``pod`` may reach 1 (``MAX_CERTAINTY``): no report can leave a cell certain to be empty, so
nothing an operator says can make the belief vanish.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from sarplanner.core.belief import Belief, update
from sarplanner.core.grid import Grid, Window
from sarplanner.core.sensor import Likelihood

MAX_CERTAINTY = 0.999
"""The highest reliability or probability of detection a report may claim."""

MAX_SIGMA_M = 1e6
"""The widest Gaussian a sighting or a datum may give (a thousand kilometres: no search is wider)."""

MAX_POLYGON_VERTICES = 13
"""A cleared area's vertices at most: what one node message carries (adapters/mavlink/node_codec.py)."""

SIGHTING_WINDOW_SIGMAS = 8.0
"""A sighting's Gaussian is evaluated this many sigmas around it (beyond, G < 1e-15: L = 1 - r)."""


def _axis_mass(edges: np.ndarray, centre: float, sigma: float) -> np.ndarray:
    """Mass of N(centre, sigma^2) between consecutive edges (the normal CDF's differences)."""
    return np.diff(ndtr((edges - centre) / sigma))


def gaussian_cell_mass(grid: Grid, window: Window, east_m: float, north_m: float, sigma_m: float) -> np.ndarray:
    """The mass of an isotropic Gaussian in each cell of ``window`` (rows, cols)."""
    c0, c1 = window.cols.start, window.cols.stop
    r0, r1 = window.rows.start, window.rows.stop
    ex = grid.west_m + np.arange(c0, c1 + 1) * grid.cell_m
    ny = grid.south_m + np.arange(r0, r1 + 1) * grid.cell_m
    return np.outer(_axis_mass(ny, north_m, sigma_m), _axis_mass(ex, east_m, sigma_m))


def polygon_mask(grid: Grid, vertices_east_north_m: np.ndarray) -> np.ndarray:
    """Cells whose centre lies inside the polygon (even-odd rule; vertices (k, 2), not closed)."""
    v = np.asarray(vertices_east_north_m, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
        raise ValueError("a polygon needs at least 3 (east, north) vertices")
    x = grid.centers_east()[None, :]
    y = grid.centers_north()[:, None]
    inside = np.zeros(grid.shape, dtype=bool)
    for (x1, y1), (x2, y2) in zip(v, np.roll(v, -1, axis=0), strict=True):
        if y1 == y2:
            continue  # a horizontal edge crosses no horizontal ray
        crosses = (y1 > y) != (y2 > y)
        x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < x_at)
    return inside


@dataclass(frozen=True, slots=True, kw_only=True)
class Sighting:
    east_m: float
    north_m: float
    sigma_m: float
    reliability: float

    def __post_init__(self) -> None:
        _finite(self.east_m, self.north_m, self.sigma_m, self.reliability)
        _sigma(self.sigma_m)
        _certainty("reliability", self.reliability)

    def likelihood(self, grid: Grid) -> Likelihood:
        r = self.reliability
        w = grid.window(self.east_m, self.north_m, SIGHTING_WINDOW_SIGMAS * self.sigma_m + grid.cell_m)
        g = gaussian_cell_mass(grid, w, self.east_m, self.north_m, self.sigma_m)
        return Likelihood(window=w, values=r * (grid.nx * grid.ny) * g + (1.0 - r), outside=1.0 - r)

    def apply(self, belief: Belief) -> Belief:
        return update(belief, [self.likelihood(belief.grid)])[0]


@dataclass(frozen=True, slots=True, kw_only=True)
class ClearedArea:
    vertices_east_north_m: tuple[tuple[float, float], ...]
    pod: float

    def __post_init__(self) -> None:
        if not 3 <= len(self.vertices_east_north_m) <= MAX_POLYGON_VERTICES:
            raise ValueError(f"a cleared area needs 3 to {MAX_POLYGON_VERTICES} vertices, "
                             f"got {len(self.vertices_east_north_m)}")
        _finite(self.pod, *(c for v in self.vertices_east_north_m for c in v))
        _certainty("pod", self.pod)

    @classmethod
    def rounded(cls, vertices_east_north_m: Iterable[Sequence[float]], pod: float) -> ClearedArea:
        """The area with its vertices rounded to float32, as node messages carry them (so the node
        that made it applies exactly what the others receive; 8 mm at 100 km)."""
        v = tuple((float(np.float32(e)), float(np.float32(n))) for e, n in vertices_east_north_m)
        return cls(vertices_east_north_m=v, pod=float(pod))

    def likelihood(self, grid: Grid) -> Likelihood:
        mask = polygon_mask(grid, np.asarray(self.vertices_east_north_m))
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if rows.size == 0:  # the polygon holds no cell centre: nothing learnt on the grid
            return Likelihood(window=_block(0, 0, 0, 0, grid.cell_m), values=np.ones((0, 0)), outside=1.0)
        r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        return Likelihood(window=_block(r0, r1, c0, c1, grid.cell_m),
                          values=np.where(mask[r0:r1, c0:c1], 1.0 - self.pod, 1.0), outside=1.0)

    def apply(self, belief: Belief) -> Belief:
        return update(belief, [self.likelihood(belief.grid)])[0]


@dataclass(frozen=True, slots=True, kw_only=True)
class Datum:
    east_m: float
    north_m: float
    sigma_m: float
    weight: float = 1.0

    def __post_init__(self) -> None:
        _finite(self.east_m, self.north_m, self.sigma_m, self.weight)
        _sigma(self.sigma_m)
        if not 0.0 < self.weight <= 1.0:
            raise ValueError(f"weight must be in (0, 1], got {self.weight}")

    def apply(self, belief: Belief) -> Belief:
        grid = belief.grid
        everywhere = _block(0, grid.ny, 0, grid.nx, grid.cell_m)
        g = gaussian_cell_mass(grid, everywhere, self.east_m, self.north_m, self.sigma_m)
        w = self.weight
        pdf = (1.0 - w) * belief.pdf + w * g
        off = max(0.0, 1.0 - float(g.sum()))
        return Belief(grid=grid, pdf=pdf, outside_mass=(1.0 - w) * belief.outside_mass + w * off)


Report = Sighting | ClearedArea | Datum


def _block(r0: int, r1: int, c0: int, c1: int, cell_m: float) -> Window:
    """Rows r0..r1-1, cols c0..c1-1 (offsets from the block's first cell centre)."""
    return Window(rows=slice(r0, r1), cols=slice(c0, c1), dx_m=np.arange(c1 - c0) * cell_m,
                  dy_m=np.arange(r1 - r0) * cell_m)


def _finite(*values: float) -> None:
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
        raise ValueError(f"not finite numbers: {values}")


def _sigma(value: float) -> None:
    if not 0.0 < value <= MAX_SIGMA_M:
        raise ValueError(f"sigma_m must be in (0, {MAX_SIGMA_M:g}], got {value}")


def _certainty(name: str, value: float) -> None:
    if not 0.0 <= value <= MAX_CERTAINTY:
        raise ValueError(f"{name} must be in [0, {MAX_CERTAINTY}], got {value}")
