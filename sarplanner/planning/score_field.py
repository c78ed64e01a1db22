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

With few vehicles on a belief the field of the whole grid costs more than it saves; a field of a
box of nodes around one vehicle's candidates (``ScoreField.around``) needs only the belief within
the footprint of the box, two FFTs about the footprint's size (1.3 ms against 4.4 ms for the
float32 bracket of 21 candidates, the paper's sensor on 10 m cells), with the same bracket.
``ScoreFields`` picks, per footprint, the grid's field, one per vehicle, or none, whichever costs least.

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
from collections import Counter, OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike
from scipy import ndimage

from sarplanner.core.belief import FFT_WORKERS, Belief, KernelSpectra
from sarplanner.core.grid import Grid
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
    # one grid's shape and a local box's or two: three spectra each bound the memory of up to 32 cached kernels
    return _Kernels(radius_cells=rk, value=KernelSpectra(value, keep=3), error=KernelSpectra(coarse, keep=3),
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
    """S at the cell-centre nodes of a box (by default every node, from two cells before the grid to
    two past it) for one belief and footprint, with the error bound of each 4 x 4 stencil in it;
    ``bounds`` brackets S at any positions whose stencils lie in the box.

    A box around one vehicle's candidates (``local``) needs only the belief within the footprint of
    it: two FFTs about the footprint's size, where the whole grid's field needs two of the grid's."""

    def __init__(self, belief: Belief, kernels: _Kernels, rows: tuple[int, int] | None = None,
                 cols: tuple[int, int] | None = None, *, local: bool = False):
        grid, pdf = belief.grid, belief.pdf
        rk, f, q = kernels.radius_cells, COARSE, kernels.error_reach
        ny, nx = grid.shape
        rows = (-2, ny + 2) if rows is None else (max(-2, rows[0]), min(ny + 2, rows[1]))
        cols = (-2, nx + 2) if cols is None else (max(-2, cols[0]), min(nx + 2, cols[1]))
        self.box = rows, cols   # the nodes it holds: [first, last + 1) of rows, then of columns
        # a local box's FFT length depends only on its size (a multiple of LOCAL_NODES, and never
        # shorter than the box needs): the kernel's spectrum is computed once for every such box
        span = (rows[1] - rows[0], cols[1] - cols[0])
        (r0, r1), (c0, c1) = _reach(rows, rk, ny), _reach(cols, rk, nx)
        crop = pdf[r0:r1, c0:c1]   # the cells within the footprint of the box
        value, shape = _node_conv(crop, kernels.value, rk, ((rows[0] - r0, rows[1] - r0), (cols[0] - c0, cols[1] - c0)),
                                  (span[0] + 2 * rk, span[1] + 2 * rk) if local else (0, 0))
        self._value = value
        # the error bound, from the belief's mass on blocks of f x f cells: the stencil whose node i
        # (nodes i - 1 .. i + 2) has i // f = a reads block a's bound
        self._blocks = ((rows[0] + 1) // f, (rows[1] - 3) // f + 1), ((cols[0] + 1) // f, (cols[1] - 3) // f + 1)
        (a_r0, a_r1), (a_c0, a_c1) = self._blocks
        (b_r0, b_r1), (b_c0, b_c1) = _reach(self._blocks[0], q, -(-ny // f)), _reach(self._blocks[1], q, -(-nx // f))
        blocks = _block_sums(pdf, (b_r0, b_r1), (b_c0, b_c1), f)
        error, coarse = _node_conv(blocks, kernels.error, q, ((a_r0 - b_r0, a_r1 - b_r0), (a_c0 - b_c0, a_c1 - b_c0)),
                                   (span[0] // f + 2 + 2 * q, span[1] // f + 2 + 2 * q) if local else (0, 0))
        self._error = np.maximum(error, 0.0)
        self._round_off = _FFT_SAFETY * 2.0**-52 * (
            math.log2(shape[0] * shape[1]) * _l2_bound(crop) * kernels.value_l1
            + math.log2(coarse[0] * coarse[1]) * _l2_bound(blocks) * kernels.error_l1)
        self._grid = grid

    @classmethod
    def around(cls, belief: Belief, kernels: _Kernels, east_m: np.ndarray, north_m: np.ndarray) -> ScoreField | None:
        """A field whose box holds the stencils of these positions (one vehicle's candidates), or None
        when one of them is beyond the grid's field."""
        g = belief.grid
        ix, iy = _nodes(g, east_m, north_m)
        if not _inside(g, ix, iy):
            return None
        return cls(belief, kernels, _local_box(int(iy.min()), int(iy.max())), _local_box(int(ix.min()), int(ix.max())),
                   local=True)

    def bounds(self, east_m: ArrayLike, north_m: ArrayLike) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) with lo <= S <= hi at each position (S as ``ExpectedDetection.at_many`` computes
        it), or None when a position's stencil leaves the box."""
        fx, fy = _node_coords(self._grid, east_m, north_m)
        ix, iy = np.floor(fx), np.floor(fy)
        (r0, r1), (c0, c1) = self.box
        if not (np.all((ix >= c0 + 1) & (ix <= c1 - 3)) and np.all((iy >= r0 + 1) & (iy <= r1 - 3))):
            return None
        wx, wy = _cubic_weights(fx - ix), _cubic_weights(fy - iy)
        cols = ix.astype(int)[:, None] - 1 - c0 + np.arange(4)  # nodes i - 1 .. i + 2, from the box's first
        rows = iy.astype(int)[:, None] - 1 - r0 + np.arange(4)
        block = self._value[rows[:, :, None], cols[:, None, :]]  # (K, 4, 4)
        s = np.einsum("ki,kij,kj->k", wy, block, wx)
        (a_r, _), (a_c, _) = self._blocks
        err = self._error[iy.astype(int) // COARSE - a_r, ix.astype(int) // COARSE - a_c] + self._round_off \
            + 1e-12 * np.abs(s)
        return s - err, s + err


LOCAL_NODES = 16   # a local box's side, in nodes, is a multiple of this


def _node_coords(g: Grid, east_m: ArrayLike, north_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Positions in node units (column, row): node 0 is the first cell's centre."""
    return ((np.atleast_1d(np.asarray(east_m, float)) - g.west_m) / g.cell_m - 0.5,
            (np.atleast_1d(np.asarray(north_m, float)) - g.south_m) / g.cell_m - 0.5)


def _nodes(g: Grid, east_m: ArrayLike, north_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The node i (column, row) whose stencil i - 1 .. i + 2 interpolates each position."""
    fx, fy = _node_coords(g, east_m, north_m)
    return np.floor(fx), np.floor(fy)


def _inside(g: Grid, ix: np.ndarray, iy: np.ndarray) -> bool:
    """Every stencil within the nodes -2 .. n + 1 of the grid's field."""
    return bool(np.all((ix >= -1) & (ix < g.nx)) and np.all((iy >= -1) & (iy < g.ny)))


def _local_box(i_min: int, i_max: int) -> tuple[int, int]:
    """Nodes from the first stencil's to the last's (i_min - 1 .. i_max + 2), widened to a multiple of
    LOCAL_NODES."""
    j0, j1 = i_min - 1, i_max + 3
    extra = -(j1 - j0) % LOCAL_NODES
    return j0 - extra // 2, j1 + extra - extra // 2


def _reach(nodes: tuple[int, int], r: int, n: int) -> tuple[int, int]:
    """The cells (or blocks) 0 .. n - 1 within r of the nodes [j0, j1)."""
    a0 = max(0, nodes[0] - r)
    return a0, max(a0, min(n, nodes[1] + r))


def _block_sums(pdf: np.ndarray, b_rows: tuple[int, int], b_cols: tuple[int, int], f: int) -> np.ndarray:
    """The belief's mass on the f x f blocks b_rows x b_cols (the last ones may stick out of the grid)."""
    cells = pdf[f * b_rows[0]:f * b_rows[1], f * b_cols[0]:f * b_cols[1]]
    shape = ((b_rows[1] - b_rows[0]) * f, (b_cols[1] - b_cols[0]) * f)
    if cells.shape != shape:
        cells = np.pad(cells, ((0, shape[0] - cells.shape[0]), (0, shape[1] - cells.shape[1])))
    rows = sum(cells[i::f] for i in range(1, f)) + cells[0::f]   # strided sums: far cheaper than a
    return sum(rows[:, i::f] for i in range(1, f)) + rows[:, 0::f]   # reduction over reshaped axes


def _node_conv(x: np.ndarray, spectra: KernelSpectra, r: int, nodes: tuple[tuple[int, int], tuple[int, int]],
               at_least: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
    """y[j] = sum over c of x[c] k[j - c + r] at the nodes j of ``nodes`` ((j0, j1) per axis, in x's
    indices, which may reach past x), k the kernel of ``spectra`` (2 r + 1 long), x zero outside:
    one circular FFT convolution, long enough that its wrap-around misses the nodes, and at least
    ``at_least`` long per axis (a local box's length set by its size alone, so that the kernel's
    spectrum serves every box of that size). Returns (y on the nodes, the FFT's shape)."""
    # node j is y[m] at m = j + r; the linear convolution is y[0 .. n + 2 r - 1]
    shape = (_fast(max(nodes[0][1] + r, x.shape[0] + r - nodes[0][0], 2 * r + 2, at_least[0])),
             _fast(max(nodes[1][1] + r, x.shape[1] + r - nodes[1][0], 2 * r + 2, at_least[1])))
    y = scipy.fft.irfft2(scipy.fft.rfft2(x, s=shape, workers=FFT_WORKERS) * spectra(shape), s=shape,
                         workers=FFT_WORKERS)
    (j0y, j1y), (j0x, j1x) = nodes
    return y[j0y + r:j1y + r, j0x + r:j1x + r], shape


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
    """The fields of one belief that vehicles plan on, per (sensor, altitude), only where a field costs
    less than scoring each vehicle's candidates directly: one of the whole grid when many vehicles
    share the footprint, else one around each vehicle's candidates (``ScoreField.around``), else none.
    Safe to share between planning threads (the grid's field is built once, the others wait for it)."""

    def __init__(self, belief: Belief, users: Iterable[tuple[Sensor, float]]):
        self.belief = belief
        self._users = Counter((s, float(a)) for s, a in users)
        self._plans: dict[tuple[Sensor, float], tuple[str, _Kernels | None, ScoreField | None]] = {}
        self._lock = threading.Lock()

    def get(self, sensor: Sensor, altitude_m: float, east_m: ArrayLike, north_m: ArrayLike) -> ScoreField | None:
        """A field covering these candidate positions of one vehicle, where it pays; else None."""
        key = (sensor, float(altitude_m))
        e, n = np.atleast_1d(np.asarray(east_m, float)), np.atleast_1d(np.asarray(north_m, float))
        with self._lock:
            if key not in self._plans:
                self._plans[key] = self._plan(sensor, float(altitude_m), e, n)
            how, kernels, whole = self._plans[key]
        if how == "local" and kernels is not None:
            return ScoreField.around(self.belief, kernels, e, n)
        return whole

    def _plan(self, sensor: Sensor, altitude_m: float, east_m: np.ndarray, north_m: np.ndarray
              ) -> tuple[str, _Kernels | None, ScoreField | None]:
        """("grid", kernels, the grid's field), ("local", kernels, None) or ("none", None, None): the
        cheapest, in cells of eq. 20 in float32, of scoring every user's candidates directly, one field
        of the grid, or one around each user's candidates (as wide as these are)."""
        grid = self.belief.grid
        if not isinstance(sensor, RangeDetectionSensor):
            return "none", None, None
        rk = _radius_cells(sensor.footprint_radius_m(altitude_m), grid.cell_m)
        if rk > MAX_RADIUS_CELLS:
            return "none", None, None
        users = self._users[(sensor, altitude_m)]
        # per user: the direct scoring it spares (a window of 2 rk - 3 cells a side, cut by the grid)
        saved = RULED_OUT * len(east_m) * min(2 * rk - 3, grid.ny) * min(2 * rk - 3, grid.nx)
        ix, iy = _nodes(grid, east_m, north_m)   # a local box as wide as these candidates' (if on the grid)
        (r0, r1), (c0, c1) = [_local_box(int(i.min()), int(i.max())) for i in (iy, ix)] if _inside(grid, ix, iy) \
            else [(0, LOCAL_NODES)] * 2
        costs = {"none": 0.0, "grid": FIELD_CELL_COST * (grid.ny + 2 * rk) * (grid.nx + 2 * rk) - users * saved,
                 "local": users * (FIELD_CELL_COST * (r1 - r0 + 2 * rk) * (c1 - c0 + 2 * rk) - saved)}
        how = min(costs, key=lambda k: costs[k])
        asked_before = _asked(sensor, altitude_m, grid.cell_m)
        # the kernels cost about a hundred local fields (130 ms for the paper's sensor on 10 m cells):
        # one vehicle pays that back only at an altitude it keeps (a simulated one, not telemetry's)
        kernels = kernels_for(sensor, altitude_m, grid.cell_m) if how == "grid" or (how == "local" and asked_before) \
            else None
        if kernels is None:
            return "none", None, None
        return how, kernels, ScoreField(self.belief, kernels) if how == "grid" else None


_ASKED: OrderedDict[tuple[Sensor, float, float], None] = OrderedDict()   # footprints fields were asked for
_ASKED_LOCK = threading.Lock()


def _asked(sensor: Sensor, altitude_m: float, cell_m: float) -> bool:
    """Whether a field of this footprint was asked for before (of the last 256 asked for); notes it."""
    key = (sensor, altitude_m, cell_m)
    with _ASKED_LOCK:
        before = key in _ASKED
        _ASKED[key] = None
        _ASKED.move_to_end(key)
        if len(_ASKED) > 256:
            _ASKED.popitem(last=False)
    return before


def _radius_cells(radius_m: float, cell_m: float) -> int:
    """The kernels' half-side in cells: the footprint, its taper, and two cells for the stencil."""
    return math.ceil(radius_m / cell_m + TAPER_CELLS) + 2
