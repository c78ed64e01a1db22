"""The search grid: cells over local east/north metres.

Arrays over the grid are indexed ``[iy, ix]``: row ``iy`` runs south to north, column ``ix``
west to east. Cell ``(iy, ix)`` covers east in ``[west_m + ix*cell_m, west_m + (ix+1)*cell_m)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sarplanner.errors import GridError


@dataclass(frozen=True, slots=True, kw_only=True)
class Window:
    """A rectangular block of grid cells, with each cell centre's offset from a reference point.

    ``rows``/``cols`` slice a grid array; ``dx_m`` (cols) and ``dy_m`` (rows) are the east and
    north offsets of the block's cell centres from the reference (e.g. a sensor position).
    """

    rows: slice
    cols: slice
    dx_m: np.ndarray
    dy_m: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.dy_m), len(self.dx_m))

    @property
    def empty(self) -> bool:
        return len(self.dx_m) == 0 or len(self.dy_m) == 0


@dataclass(frozen=True, slots=True, kw_only=True)
class Grid:
    """``nx`` x ``ny`` square cells of ``cell_m`` metres, south-west corner at (west_m, south_m)."""

    west_m: float
    south_m: float
    cell_m: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        if self.cell_m <= 0 or self.nx < 1 or self.ny < 1:
            raise GridError(f"invalid grid: cell {self.cell_m} m, {self.nx} x {self.ny} cells")

    @classmethod
    def centered(cls, *, center_east_m: float, center_north_m: float, width_m: float,
                 height_m: float, cell_m: float) -> Grid:
        nx, ny = int(round(width_m / cell_m)), int(round(height_m / cell_m))
        return cls(west_m=center_east_m - nx * cell_m / 2, south_m=center_north_m - ny * cell_m / 2,
                   cell_m=cell_m, nx=nx, ny=ny)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def east_m(self) -> float:
        return self.west_m + self.nx * self.cell_m

    @property
    def north_m(self) -> float:
        return self.south_m + self.ny * self.cell_m

    @property
    def cell_area_m2(self) -> float:
        return self.cell_m * self.cell_m

    def centers_east(self) -> np.ndarray:
        return self.west_m + (np.arange(self.nx) + 0.5) * self.cell_m

    def centers_north(self) -> np.ndarray:
        return self.south_m + (np.arange(self.ny) + 0.5) * self.cell_m

    def contains(self, east_m: float, north_m: float) -> bool:
        return self.west_m <= east_m < self.east_m and self.south_m <= north_m < self.north_m

    def cell_of(self, east_m: float, north_m: float) -> tuple[int, int]:
        """(iy, ix) of the cell containing the point; GridError if it is off the grid."""
        if not self.contains(east_m, north_m):
            raise GridError(f"point ({east_m:.1f} E, {north_m:.1f} N) m is outside the grid "
                            f"[{self.west_m}, {self.east_m}) x [{self.south_m}, {self.north_m})")
        # clamped: a point a hair west of east_m can round to index nx in the division
        return (min(int((north_m - self.south_m) // self.cell_m), self.ny - 1),
                min(int((east_m - self.west_m) // self.cell_m), self.nx - 1))

    def box(self, east_m: np.ndarray, north_m: np.ndarray, radius_m: float) -> tuple[slice, slice]:
        """(rows, cols) of the box bounding the windows of several points (empty when all are off the grid)."""
        lo = self.window(float(np.min(east_m)), float(np.min(north_m)), radius_m)
        hi = self.window(float(np.max(east_m)), float(np.max(north_m)), radius_m)
        r0, c0 = min(lo.rows.start, self.ny), min(lo.cols.start, self.nx)
        return (slice(r0, max(r0, min(hi.rows.stop, self.ny))), slice(c0, max(c0, min(hi.cols.stop, self.nx))))

    def window(self, east_m: float, north_m: float, radius_m: float) -> Window:
        """Cells whose centres lie within a square of half-side ``radius_m`` around the point.

        Clipped to the grid (possibly empty when the point is far off the grid).
        """
        fx = (east_m - self.west_m) / self.cell_m - 0.5  # fractional column of the point
        fy = (north_m - self.south_m) / self.cell_m - 0.5
        r = radius_m / self.cell_m
        c0, c1 = max(0, math.ceil(fx - r)), min(self.nx, math.floor(fx + r) + 1)
        r0, r1 = max(0, math.ceil(fy - r)), min(self.ny, math.floor(fy + r) + 1)
        c1, r1 = max(c0, c1), max(r0, r1)
        dx = (np.arange(c0, c1) - fx) * self.cell_m
        dy = (np.arange(r0, r1) - fy) * self.cell_m
        return Window(rows=slice(r0, r1), cols=slice(c0, c1), dx_m=dx, dy_m=dy)
