"""Rewards: how much a sensor pose would find, separate from the optimisers that use them.

``ExpectedDetection`` gives the one-step greedy reward of the paper, 1 - q for a single sensor:
sum over cells of belief * P_D(cell | sensor pose), with P_D from eq. 20 evaluated **exactly at
the sensor's continuous position** (the same window and values as the filter's likelihood,
``Sensor.window_p_detect``): nothing is interpolated, so the score of a candidate
does not depend on where the cell centres fall. ``at_many`` scores all of a vehicle's candidate
positions in one vectorised call (``window_p_detect_many``: one bounding window, K slices);
``bounds_many`` brackets the same scores from a float32 evaluation, so that a planner can rule
out candidates cheaply and score only the rest exactly (``greedy.best_candidate``); with a
``ScoreField`` of the belief (many vehicles planning on one belief), ``field_bounds_many``
brackets them cheaper still, from one FFT convolution per step (planning.score_field).

(An earlier version interpolated bilinearly between cached cell-centre values; its decisions
changed with the cell size, fig. 7 P_60 0.646 / 0.656 / 0.708 at 10 / 20 / 40 m cells, so it
was removed.)
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from sarplanner.core.belief import Belief
from sarplanner.core.sensor import Sensor
from sarplanner.planning.score_field import ScoreField

SensorPose = tuple[Sensor, float, float, float]  # (sensor, east_m, north_m, altitude_m)

# Candidates per vectorised block: bounds the (K, rows, cols) temporary (about 21 x 231^2 floats
# for the paper's sensor on a 10 m grid).
_CHUNK = 32


class ExpectedDetection:
    """1 - q of one sensor at any (east, north) on a fixed belief, exact (eq. 20 at that point)."""

    def __init__(self, belief: Belief, sensor: Sensor, altitude_m: float, field: ScoreField | None = None):
        self._belief = belief
        self._sensor = sensor
        self._alt = float(altitude_m)
        self._field = field  # this belief's, sensor's and altitude's, if the caller has one

    def at(self, east_m: float, north_m: float) -> float:
        return float(self.at_many([east_m], [north_m])[0])

    def at_many(self, east_m: ArrayLike, north_m: ArrayLike) -> np.ndarray:
        """Exact expected detection at each of K positions (one vectorised window per chunk)."""
        e = np.asarray(east_m, float).ravel()
        n = np.asarray(north_m, float).ravel()
        out = np.zeros(len(e))
        pdf, grid = self._belief.pdf, self._belief.grid
        for k in range(0, len(e), _CHUNK):
            w, p = self._sensor.window_p_detect_many(grid, e[k:k + _CHUNK], n[k:k + _CHUNK], self._alt)
            if not w.empty:
                out[k:k + _CHUNK] = np.einsum("kij,ij->k", p, pdf[w.rows, w.cols])
        return out

    def field_bounds_many(self, east_m: ArrayLike, north_m: ArrayLike) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) with lo <= ``at_many`` <= hi from the score field, if there is one and it covers
        every position; else None."""
        return None if self._field is None else self._field.bounds(east_m, north_m)

    def bounds_many(self, east_m: ArrayLike, north_m: ArrayLike) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) with lo <= ``at_many`` <= hi at each position, about twice as cheap, for sensors that
        can bound a cheaper evaluation (``expected_detection_bounds``: eq. 20 in float32); else None."""
        bounds = getattr(self._sensor, "expected_detection_bounds", None)
        if bounds is None:
            return None
        e = np.asarray(east_m, float).ravel()
        n = np.asarray(north_m, float).ravel()
        lo, hi = np.zeros(len(e)), np.zeros(len(e))
        for k in range(0, len(e), _CHUNK):
            chunk = bounds(self._belief.grid, self._belief.pdf, e[k:k + _CHUNK], n[k:k + _CHUNK], self._alt)
            if chunk is None:
                return None
            lo[k:k + _CHUNK], hi[k:k + _CHUNK] = chunk
        return lo, hi


def no_detection_product(belief: Belief, sensors_poses: Iterable[SensorPose]) -> np.ndarray:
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


def joint_expected_detection(belief: Belief, sensors_poses: Iterable[SensorPose]) -> float:
    """1 - q of eq. 6 for several sensors observing together: overlaps are counted once."""
    return float(belief.pdf.sum() - no_detection_product(belief, sensors_poses).sum())
