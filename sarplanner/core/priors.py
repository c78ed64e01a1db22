"""Prior target PDFs on the grid: Gaussian, Gaussian mixture (the figure-9 multimodal prior)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sarplanner.core.belief import Belief
from sarplanner.core.grid import Grid


def _gaussian_density(grid: Grid, east_m: float, north_m: float, sigma_east_m: float,
                      sigma_north_m: float) -> np.ndarray:
    gx = np.exp(-0.5 * ((grid.centers_east() - east_m) / sigma_east_m) ** 2) / sigma_east_m
    gy = np.exp(-0.5 * ((grid.centers_north() - north_m) / sigma_north_m) ** 2) / sigma_north_m
    return np.outer(gy, gx)


def gaussian_prior(grid: Grid, *, east_m: float, north_m: float, sigma_m: float,
                   sigma_north_m: float | None = None) -> Belief:
    """An axis-aligned Gaussian prior (symmetric when only ``sigma_m`` is given)."""
    sn = sigma_m if sigma_north_m is None else sigma_north_m
    return Belief.from_density(grid, _gaussian_density(grid, east_m, north_m, sigma_m, sn))


def mixture_prior(grid: Grid, components: Sequence[tuple[float, float, float, float]]) -> Belief:
    """A Gaussian mixture: each component is (weight, east_m, north_m, sigma_m)."""
    d = np.zeros(grid.shape)
    for weight, e, n, s in components:
        d += weight * _gaussian_density(grid, e, n, s, s)
    return Belief.from_density(grid, d)
