"""Rewards: how much a sensor pose would find, separate from the optimisers that use them.

``ExpectedDetection`` gives the one-step greedy reward of the paper, 1 - q for a single sensor:
sum over cells of belief * P_D(cell | sensor pose). It is evaluated exactly at cell centres (a
dot product of the belief with a pre-computed eq. 20 stencil) and interpolated bilinearly in
between, with the cell-centre values cached, so scoring dozens of candidate headings costs a
handful of window dot products. The interpolation error is second order in cell / d_std.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from sarplanner.core.belief import Belief
from sarplanner.core.sensor import RangeDetectionSensor


@lru_cache(maxsize=64)
def _stencil(sensor: RangeDetectionSensor, altitude_m: float, cell_m: float) -> np.ndarray:
    radius = sensor.footprint_radius_m(altitude_m)
    r = int(math.floor(radius / cell_m))
    off = np.arange(-r, r + 1) * cell_m
    ground = np.hypot(off[:, None], off[None, :])
    stencil = sensor.p_detect(ground, altitude_m)
    stencil.setflags(write=False)
    return stencil


class ExpectedDetection:
    """1 - q of one sensor at any (east, north) on a fixed belief (bilinear between cells)."""

    def __init__(self, belief: Belief, sensor: RangeDetectionSensor, altitude_m: float):
        self._pdf = belief.pdf
        self._grid = belief.grid
        self._stencil = _stencil(sensor, float(altitude_m), belief.grid.cell_m)
        self._r = self._stencil.shape[0] // 2
        self._cache: dict[tuple[int, int], float] = {}

    def at_cell(self, iy: int, ix: int) -> float:
        """Exact expected detection with the sensor above the centre of cell (iy, ix)."""
        key = (iy, ix)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        ny, nx = self._grid.shape
        r = self._r
        y0, y1, x0, x1 = iy - r, iy + r + 1, ix - r, ix + r + 1
        cy0, cy1, cx0, cx1 = max(0, y0), min(ny, y1), max(0, x0), min(nx, x1)
        if cy0 >= cy1 or cx0 >= cx1:
            value = 0.0
        else:
            block = self._pdf[cy0:cy1, cx0:cx1]
            st = self._stencil[cy0 - y0:cy1 - y0, cx0 - x0:cx1 - x0]
            value = float(np.einsum("ij,ij->", block, st))
        self._cache[key] = value
        return value

    def at(self, east_m: float, north_m: float) -> float:
        g = self._grid
        fx = (east_m - g.west_m) / g.cell_m - 0.5
        fy = (north_m - g.south_m) / g.cell_m - 0.5
        ix, iy = math.floor(fx), math.floor(fy)
        tx, ty = fx - ix, fy - iy
        v00, v01 = self.at_cell(iy, ix), self.at_cell(iy, ix + 1)
        v10, v11 = self.at_cell(iy + 1, ix), self.at_cell(iy + 1, ix + 1)
        return ((1 - ty) * ((1 - tx) * v00 + tx * v01) + ty * ((1 - tx) * v10 + tx * v11))

    def at_many(self, east_m, north_m) -> np.ndarray:
        return np.array([self.at(float(e), float(n)) for e, n in zip(east_m, north_m, strict=True)])


def no_detection_product(belief: Belief, sensors_poses) -> np.ndarray:
    """The belief times the joint no-detection likelihood of several sensors (eq. 5, unnormalised).

    ``sensors_poses`` is a sequence of (sensor, east_m, north_m, altitude_m); each likelihood is
    exact (eq. 20 at the continuous sensor position, on its local window). The sum of the result
    plus the belief's ``outside_mass`` is q of eq. 6 for those sensors together.
    """
    pdf = belief.pdf.copy()
    for sensor, east_m, north_m, alt_m in sensors_poses:
        w, p = sensor.window_p_detect(belief.grid, east_m, north_m, alt_m)
        if not w.empty:
            pdf[w.rows, w.cols] *= 1.0 - p
    return pdf


def joint_expected_detection(belief: Belief, sensors_poses) -> float:
    """1 - q of eq. 6 for several sensors observing together: overlaps are counted once."""
    return float(belief.pdf.sum() - no_detection_product(belief, sensors_poses).sum())
