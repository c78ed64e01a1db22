"""The greedy score at every position of a belief at once, bracketed: for many vehicles on one belief.

The reward of a sensor at (east, north) is S(x) = sum over cells c of belief(c) * P_D(c - x)
(``reward.ExpectedDetection``), eq. 20 cut to zero beyond the footprint's radius R. With one
belief shared by many vehicles (the simulator's and the service's reliable links), scoring each
vehicle's candidates costs a window of eq. 20 per candidate. ``ScoreField`` instead computes, by
FFT, the convolution of the belief with the footprint at every cell centre, once per step, and
brackets S at any continuous position from it:

- **Value**: the footprint is tapered smoothly to zero over [R, R + taper] (``_taper``, five
  times differentiable). The tapered score S_t(x) is smooth in x; it is interpolated by the
  tensor-product cubic through the 4 x 4 cell centres around x.
- **Interpolation error**, per axis: at most 0.5625 h^4 / 4! times the largest |d^4 S_t / dx^4|
  over the stencil's square (the cubic's remainder; 0.5625 is the largest |omega(t)| on the middle
  interval), the other axis times 1.25 (the cubic's Lebesgue constant there). That largest fourth
  derivative is at most the belief convolved with an envelope of the footprint's: |d^4 P_t| from
  fourth differences on a grid ``FINE`` times finer than the cells, maximised over the stencil's
  square, doubled for the sampling (``MARGIN``; measured: the bracket stays ten times wider than
  the error).
- **The cut**: S_t counts the cells at R < rho < R + taper, which the exact score does not;
  each holds P_D <= P_D(R), so S lies in [S_t - P_D(R) * (mass on that annulus), S_t].
- Those two bounds are one convolution of the belief's mass on blocks of ``COARSE`` cells with
  the bound's kernel maximised over a block (four times cheaper than on cells, a little wider).
- **Round-off**: each FFT convolution's error is below ``log2(n) * eps * |input|_2 * |kernel|_1``
  (the standard bound for FFT-based convolution) times a safety factor, added to the bracket.

The bracket is around 1e-5 of the score for the paper's sensor at 250 m on 10 m cells near the
belief's mass, narrower than the float32 one (``Sensor.expected_detection_bounds``); far from
the mass, where the footprint's cut dominates the score, it is wider and settles fewer
vehicles. Candidates it cannot rule out are scored exactly as before, so the decisions
are the same with or without the field (a test compares them). Sensors that are not the
range-detection model, that clip P_D at 1, whose footprint is too sharp for the cells (P_D
changing by a factor e within ``MIN_SCALE_CELLS`` cells) or too wide (``MAX_RADIUS_CELLS``)
get no field: the planner scores them directly, as it does when the field would cost more
than that (``ScoreFields``).
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike
from scipy import ndimage

from sarplanner.core.belief import FFT_WORKERS, Belief, KernelSpectra
from sarplanner.core.sensor import RangeDetectionSensor, Sensor, _needs_clip

FINE = 4             # fine samples per cell for the fourth-derivative envelope
MARGIN = 2.0         # on that envelope: the maximum can fall between fine samples
TAPER_CELLS = 3      # the footprint's taper beyond its radius, in cells
COARSE = 2           # the error bound is convolved on blocks of COARSE x COARSE cells (four times cheaper)
# A footprint that changes by a factor e within fewer cells than this gets no field: the bracket
# grows as (cell / that length)^4, and at 2 cells (the paper's sensor on 20 m cells) it is too wide
# to rule candidates out (measured: figure 9 simulated 30 % slower with a field than without).
MIN_SCALE_CELLS = 3.0
# A footprint more than this many cells across its radius gets no field: its fine-grid envelope
# alone would need (8 x radius)^2 samples (at 256, about 35 MB an array; the paper's sensor at 250 m
# on 10 m cells has 120), and so wide a window is wider than most grids anyway.
MAX_RADIUS_CELLS = 256
_FFT_SAFETY = 16.0   # on the FFT's round-off bound (and the interpolation's Lebesgue constants)
_REMAINDER = 0.5625 / 24.0
# A field (one full-size FFT convolution, one on blocks) costs about as much as FIELD_CELL_COST
# cells of eq. 20 in float32 per cell of the grid padded by the footprint (measured 4.3-8.7 on
# 200^2-1000^2: bench/score_field.py); it saves the direct scoring of the vehicles whose
# candidates it rules out, RULED_OUT of them (a fifth to nine tenths on the bench's cases, more
# the closer they fly to the mass).
FIELD_CELL_COST = 7.0
RULED_OUT = 0.5


@dataclass(frozen=True, slots=True)
class _Kernels:
    """A footprint's tapered P_D at integer cell offsets, and its error kernel for the centre of a
    4 x 4 stencil (interpolation remainder plus the cut's annulus) on blocks of ``COARSE`` cells."""

    radius_cells: int
    value: KernelSpectra
    error: KernelSpectra   # flipped: the bound is a convolution of block masses with it
    error_reach: int       # error[q + error_reach] bounds a block q blocks from the stencil's block
    value_l1: float
    error_l1: float


def _taper(t: np.ndarray) -> np.ndarray:
    """1 at t <= 0, 0 at t >= 1, five times continuously differentiable between (degree-11 smoothstep)."""
    t = np.clip(t, 0.0, 1.0)
    s = t**6 * (462 - 1980 * t + 3465 * t**2 - 3080 * t**3 + 1386 * t**4 - 252 * t**5)
    out: np.ndarray = 1.0 - s
    return out


@lru_cache(maxsize=32)
def _kernels(sensor: RangeDetectionSensor, altitude_m: float, cell_m: float) -> _Kernels | None:
    # P_D's log falls at most 4 / d + 2 alpha per metre (d >= altitude): its shortest length scale
    scale = 1.0 / (4.0 / altitude_m + 2.0 * sensor.alpha_per_m) if altitude_m > 0 else 0.0
    if scale < MIN_SCALE_CELLS * cell_m or _needs_clip(sensor, altitude_m):
        return None
    radius = sensor.footprint_radius_m(altitude_m)
    rk = _radius_cells(radius, cell_m)
    if rk > MAX_RADIUS_CELLS:
        return None
    taper = TAPER_CELLS * cell_m
    h2 = altitude_m * altitude_m

    def tapered(rho: np.ndarray) -> np.ndarray:
        p: np.ndarray = sensor.p_detect_at_distance(np.sqrt(h2 + rho * rho)) * _taper((rho - radius) / taper)
        return p

    off = np.arange(-rk, rk + 1) * cell_m
    value = tapered(np.hypot(off[None, :], off[:, None]))
    # fourth differences on a fine grid reaching 1.5 cells (the stencil) past the half-integer offsets
    n_f = (rk + 3) * FINE
    fine = np.arange(-n_f, n_f + 1) * (cell_m / FINE)
    p_f = tapered(np.hypot(fine[None, :], fine[:, None]))
    d4 = np.abs(p_f[:, 4:] - 4 * p_f[:, 3:-1] + 6 * p_f[:, 2:-2] - 4 * p_f[:, 1:-3] + p_f[:, :-4])[2:-2, :]
    d4 /= (cell_m / FINE) ** 4
    envelope = ndimage.maximum_filter(d4 + 1.25 * d4.T, size=3 * FINE + 1, mode="nearest")
    centre = n_f - 2  # index of offset 0 in the trimmed fine arrays
    half = np.arange(-rk - 1, rk + 1) + 0.5  # half-integer offsets, in cells
    at = np.rint(centre + half * FINE).astype(int)
    error = MARGIN * _REMAINDER * cell_m**4 * envelope[np.ix_(at, at)]
    # the annulus the taper adds: cells whose distance from the stencil's centre is within half a
    # cell diagonal (the position's room in its cell) of [R, R + taper], each P_D(R) at most
    rho = np.hypot(half[None, :], half[:, None]) * cell_m
    reach = cell_m / math.sqrt(2.0)
    ring = (rho >= radius * (1 - 1e-9) - reach) & (rho <= radius + taper + reach)
    error += ring * float(sensor.p_detect_at_distance(math.hypot(altitude_m, radius * (1 - 1e-9))))
    coarse, reach_q = _coarse_error(error, rk)
    # one grid, one padded shape: two spectra each bound the memory of up to 32 cached kernels
    return _Kernels(radius_cells=rk, value=KernelSpectra(value, keep=2), error=KernelSpectra(coarse, keep=2),
                    error_reach=reach_q, value_l1=float(value.sum()), error_l1=float(coarse.sum()))


def _coarse_error(error: np.ndarray, rk: int) -> tuple[np.ndarray, int]:
    """The error kernel on blocks: error[a] (a = 0 .. 2 rk + 1) bounds cell c for the stencil of node i
    at a = c - i + rk; with c = F b + t and i = F a' + r (t, r in 0 .. F - 1), c - i + rk lies within
    F - 1 of F (b - a') + rk, so the maximum over that range bounds every cell of block b for every
    stencil of block a'. Returned flipped (a convolution), with its reach Q: entry Q - q for q = b - a'."""
    f = COARSE
    reach_q = -(-(rk + f) // f)
    padded = np.zeros((2 * rk + 2 + 2 * f * (reach_q + 1),) * 2)
    o = f * (reach_q + 1)
    padded[o:o + 2 * rk + 2, o:o + 2 * rk + 2] = error
    spread = ndimage.maximum_filter(padded, size=2 * f - 1, mode="constant")
    q = np.arange(-reach_q, reach_q + 1)
    at = o + f * q + rk
    return spread[np.ix_(at, at)][::-1, ::-1].copy(), reach_q


def kernels_for(sensor: Sensor, altitude_m: float, cell_m: float) -> _Kernels | None:
    """The field's kernels for this sensor and altitude, or None when it gets no field (see module)."""
    if not isinstance(sensor, RangeDetectionSensor):
        return None
    return _kernels(sensor, float(altitude_m), float(cell_m))


class ScoreField:
    """S at every cell centre (and two cells past the grid's edges) for one belief and footprint, with
    the error bound of each 4 x 4 stencil; ``bounds`` brackets S at any positions inside."""

    def __init__(self, belief: Belief, kernels: _Kernels):
        grid, pdf = belief.grid, belief.pdf
        rk, f, q = kernels.radius_cells, COARSE, kernels.error_reach
        ny, nx = grid.shape
        # circular convolutions: a length of n + rk + 2 keeps the wrap-around out of the nodes -2 .. n + 1
        shape = (_fast(max(ny + rk + 2, 2 * rk + 2)), _fast(max(nx + rk + 2, 2 * rk + 2)))
        value = scipy.fft.irfft2(scipy.fft.rfft2(pdf, s=shape, workers=FFT_WORKERS) *
                                 kernels.value(shape), s=shape, workers=FFT_WORKERS)
        # value[j + rk] is S_t at node j = -2 .. n+1 (node 0 the first cell centre)
        self._value = value[rk - 2:ny + rk + 2, rk - 2:nx + rk + 2]
        # the error bound, from the belief's mass on blocks of f x f cells: blocks[a + q] bounds every
        # stencil whose node i (nodes i - 1 .. i + 2) has i // f = a, i = -1 .. n - 1
        by, bx = -(-ny // f), -(-nx // f)
        blocks = np.zeros((by * f, bx * f))
        blocks[:ny, :nx] = pdf
        blocks = blocks.reshape(by, f, bx, f).sum(axis=(1, 3))
        coarse = (_fast(by + 2 * q + 1), _fast(bx + 2 * q + 1))
        error = scipy.fft.irfft2(scipy.fft.rfft2(blocks, s=coarse, workers=FFT_WORKERS) *
                                 kernels.error(coarse), s=coarse, workers=FFT_WORKERS)
        self._error = np.maximum(error[:by + 2 * q + 1, :bx + 2 * q + 1], 0.0)
        self._reach = q
        self._round_off = _FFT_SAFETY * 2.0**-52 * (
            math.log2(shape[0] * shape[1]) * _l2_bound(pdf) * kernels.value_l1
            + math.log2(coarse[0] * coarse[1]) * _l2_bound(blocks) * kernels.error_l1)
        self._grid = grid

    def bounds(self, east_m: ArrayLike, north_m: ArrayLike) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) with lo <= S <= hi at each position (S as ``ExpectedDetection.at_many`` computes
        it), or None when a position's stencil leaves the field (far off the grid)."""
        g = self._grid
        fx = (np.atleast_1d(np.asarray(east_m, float)) - g.west_m) / g.cell_m - 0.5
        fy = (np.atleast_1d(np.asarray(north_m, float)) - g.south_m) / g.cell_m - 0.5
        ix, iy = np.floor(fx), np.floor(fy)
        if not (np.all((ix >= -1) & (ix < g.nx)) and np.all((iy >= -1) & (iy < g.ny))):
            return None
        wx, wy = _cubic_weights(fx - ix), _cubic_weights(fy - iy)
        cols = ix.astype(int)[:, None] + 1 + np.arange(4)  # node i - 1 sits at index i + 1 of _value
        rows = iy.astype(int)[:, None] + 1 + np.arange(4)
        block = self._value[rows[:, :, None], cols[:, None, :]]  # (K, 4, 4)
        s = np.einsum("ki,kij,kj->k", wy, block, wx)
        q = self._reach
        err = self._error[iy.astype(int) // COARSE + q, ix.astype(int) // COARSE + q] + self._round_off \
            + 1e-12 * np.abs(s)
        return s - err, s + err


def _fast(n: int) -> int:
    return int(scipy.fft.next_fast_len(n, real=True))


def _l2_bound(a: np.ndarray) -> float:
    """An upper bound of the 2-norm of a non-negative array: sqrt(max * sum)."""
    return math.sqrt(float(np.max(a)) * float(a.sum())) if a.size else 0.0


def _cubic_weights(t: np.ndarray) -> np.ndarray:
    """Lagrange weights of the nodes -1, 0, 1, 2 at t in [0, 1), shape (K, 4)."""
    return np.stack([-t * (t - 1) * (t - 2) / 6, (t + 1) * (t - 1) * (t - 2) / 2,
                     -(t + 1) * t * (t - 2) / 2, (t + 1) * t * (t - 1) / 6], axis=1)


class ScoreFields:
    """The fields of one belief that several vehicles plan on, one per (sensor, altitude), built the first
    time a planner asks and only where that is cheaper than scoring each vehicle's candidates directly.
    Safe to share between planning threads (one builds, the others wait for it)."""

    def __init__(self, belief: Belief, users: Iterable[tuple[Sensor, float]]):
        self.belief = belief
        self._users = Counter((s, float(a)) for s, a in users)
        self._built: dict[tuple[Sensor, float], ScoreField | None] = {}
        self._lock = threading.Lock()

    def get(self, sensor: Sensor, altitude_m: float, positions: int) -> ScoreField | None:
        """The field for this footprint, when its users' ``positions`` candidates each would cost more
        to score directly; else None."""
        key = (sensor, float(altitude_m))
        with self._lock:
            if key not in self._built:
                self._built[key] = self._build(sensor, float(altitude_m), positions * self._users[key])
            return self._built[key]

    def _build(self, sensor: Sensor, altitude_m: float, positions: int) -> ScoreField | None:
        grid = self.belief.grid
        if not isinstance(sensor, RangeDetectionSensor):
            return None
        rk = _radius_cells(sensor.footprint_radius_m(altitude_m), grid.cell_m)
        if rk > MAX_RADIUS_CELLS:
            return None
        window = (2 * rk - 3) ** 2
        padded = (grid.ny + 2 * rk) * (grid.nx + 2 * rk)
        if RULED_OUT * positions * window < FIELD_CELL_COST * padded:  # cheaper to score directly
            return None
        kernels = kernels_for(sensor, altitude_m, grid.cell_m)
        return None if kernels is None else ScoreField(self.belief, kernels)


def _radius_cells(radius_m: float, cell_m: float) -> int:
    """The kernels' half-side in cells: the footprint, its taper, and two cells for the stencil."""
    return math.ceil(radius_m / cell_m + TAPER_CELLS) + 2
