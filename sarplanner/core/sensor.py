"""Sensor models: the probability of detecting a target in each cell from a sensor pose.

``RangeDetectionSensor`` is the downward-looking radar of the paper, eq. 20:

    P_D(d) = P_std * (d_std / d)^4 * exp(-2 (alpha d - alpha_std d_std)),   d = sqrt(h^2 + r^2)

with h the sensor altitude and r the ground range to the target. Values above 1 (possible
when d < d_std) are clipped to 1. The model is evaluated only on a local window around the
sensor: out to the ground range where P_D falls below ``min_p_detect`` (about 1150 m for the
paper's parameters at h = 250 m), or ``max_ground_range_m`` if that is set and smaller.
Beyond it P_D is zero. Truncating far below any value that matters keeps results independent
of the cell size, which a hard cut at the paper's "~400 m" would not.

``Sensor`` is the role every sensor model plays (what the filter, the rewards, the planners and
the mission loader ask of one); ``SENSOR_KINDS`` names the models a mission's
``[sensors.NAME] kind = "..."`` can choose (``register_sensor`` adds one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from sarplanner.core.grid import Grid, Window

_POSITIONS_PER_PASS = 4  # window_p_detect_many: 4 windows of the paper's sensor on 10 m cells are ~1 MB


@dataclass(frozen=True, slots=True, kw_only=True)
class Likelihood:
    """p(z | target in cell) for one observation: ``values`` on ``window``, ``outside`` elsewhere."""

    window: Window
    values: np.ndarray
    outside: float


class Sensor(Protocol):
    """A sensor model: P_D around a sensor pose, zero beyond a footprint radius.

    Implementations are immutable and hashable (likelihoods and footprints are memoised on
    them), and a frozen dataclass whose fields are numbers is what a mission file can build.
    """

    def __hash__(self) -> int: ...

    def footprint_radius_m(self, altitude_m: float) -> float:
        """Ground range beyond which P_D is zero: the window every other method works on."""
        ...

    def p_detect(self, ground_range_m: ArrayLike, altitude_m: float) -> np.ndarray:
        """P_D for targets at these ground ranges from a sensor at this altitude."""
        ...

    def window_p_detect(self, grid: Grid, east_m: float, north_m: float, altitude_m: float
                        ) -> tuple[Window, np.ndarray]:
        """P_D on the cells of the footprint window around one sensor position."""
        ...

    def window_p_detect_many(self, grid: Grid, east_m: ArrayLike, north_m: ArrayLike, altitude_m: float
                             ) -> tuple[Window, np.ndarray]:
        """P_D of K positions, shape (K, rows, cols), on the box bounding their windows."""
        ...

    def likelihood(self, grid: Grid, east_m: float, north_m: float, altitude_m: float,
                   detected: bool) -> Likelihood:
        """p(z | x) of eq. 3 for one observation."""
        ...


def likelihood_from_p_detect(window: Window, p: np.ndarray, detected: bool) -> Likelihood:
    """Eq. 3's p(z | x) from P_D on a window: P_D for a detection, 1 - P_D otherwise."""
    if detected:
        return Likelihood(window=window, values=p, outside=0.0)
    return Likelihood(window=window, values=1.0 - p, outside=1.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class RangeDetectionSensor:
    """Eq. 20 detection likelihood; parameters as named in the paper (metres, 1/metres)."""

    p_std: float = 0.8
    d_std_m: float = 250.0
    alpha_per_m: float = 1.0 / 250.0
    alpha_std_per_m: float = 1.0 / 250.0
    max_ground_range_m: float | None = None
    min_p_detect: float = 1e-6

    def __post_init__(self) -> None:
        if not (0.0 < self.p_std <= 1.0):
            raise ValueError(f"p_std must be in (0, 1], got {self.p_std}")
        if self.d_std_m <= 0 or self.alpha_per_m < 0 or self.alpha_std_per_m < 0:
            raise ValueError("d_std_m must be > 0 and alphas >= 0")
        if not (0.0 < self.min_p_detect < 1.0):
            raise ValueError(f"min_p_detect must be in (0, 1), got {self.min_p_detect}")

    def p_detect_at_distance(self, d_m: ArrayLike) -> np.ndarray:
        """Eq. 20 as a function of slant distance d (scalar or array), clipped to [0, 1]."""
        d = np.asarray(d_m, dtype=float)
        d2 = d * d
        with np.errstate(divide="ignore", over="ignore"):  # d -> 0 (sensor on the target): P -> inf, clipped to 1
            p = self._scale() / (d2 * d2) * np.exp(-2.0 * self.alpha_per_m * d)
        clipped: np.ndarray = np.minimum(p, 1.0)
        return clipped

    def p_detect(self, ground_range_m: ArrayLike, altitude_m: float) -> np.ndarray:
        """P_D for a target at ground range r from a sensor at altitude h (eq. 20), windowed."""
        r = np.asarray(ground_range_m, dtype=float)
        p = self.p_detect_at_distance(np.sqrt(altitude_m * altitude_m + r * r))
        return np.where(r <= self.footprint_radius_m(altitude_m), p, 0.0)

    def _scale(self) -> float:
        return self.p_std * self.d_std_m**4 * math.exp(2.0 * self.alpha_std_per_m * self.d_std_m)

    def footprint_radius_m(self, altitude_m: float) -> float:
        """Ground range beyond which P_D is taken as zero (see the module docstring)."""
        return _footprint_radius(self, float(altitude_m))

    def window_p_detect(self, grid: Grid, east_m: float, north_m: float, altitude_m: float
                        ) -> tuple[Window, np.ndarray]:
        """P_D on the cells around a sensor at (east, north, altitude); zero beyond the footprint."""
        radius = self.footprint_radius_m(altitude_m)
        w = grid.window(east_m, north_m, radius)
        p = np.empty(w.shape)
        with np.errstate(divide="ignore", over="ignore"):  # d -> 0 as in p_detect_at_distance
            self._eq20_into(p, w.dy_m * w.dy_m, w.dx_m * w.dx_m, altitude_m, radius)
        return w, p

    def _eq20_into(self, out: np.ndarray, dy2: np.ndarray, dx2: np.ndarray, altitude_m: float,
                   radius_m: float) -> None:
        """Eq. 20 on the cells at squared offsets dy2 (rows) x dx2 (cols), zero beyond the footprint;
        dy2 (..., rows) and dx2 (..., cols) may hold several positions, ``out`` is (..., rows, cols).

        The same numbers as ``p_detect_at_distance`` (to round-off), in a few passes over an array
        that stays in cache: cells beyond the footprint get d^2 = inf, which eq. 20 sends to 0."""
        h2 = altitude_m * altitude_m
        d2 = np.add((dy2 + h2)[..., :, None], dx2[..., None, :])
        np.copyto(d2, np.inf, where=d2 > radius_m * radius_m + h2)
        if self.alpha_per_m > 0:
            np.sqrt(d2, out=out)
            out *= -2.0 * self.alpha_per_m
            np.exp(out, out=out)
        else:  # no absorption (and no 0 * inf)
            out.fill(1.0)
        d2 *= d2                                           # now d^4
        np.divide(out, d2, out=out)  # d = 0 gives inf (the caller ignores the warning), clipped below
        out *= self._scale()
        if _needs_clip(self, altitude_m):  # eq. 20 falls with d >= h: else no clip needed
            np.minimum(out, 1.0, out=out)

    def window_p_detect_many(
        self, grid: Grid, east_m: ArrayLike, north_m: ArrayLike, altitude_m: float,
        dtype: type = np.float64, *, within: tuple[slice, slice] | None = None,
    ) -> tuple[Window, np.ndarray]:
        """``window_p_detect`` for K sensor positions at once (vectorised over candidate poses).

        Returns one window, the bounding box of every position's window, and P_D of shape
        (K, rows, cols) on it: each slice is exactly eq. 20 at that continuous position, zero
        beyond its footprint (so the box holds the same values as K calls of ``window_p_detect``).
        ``dtype=np.float32`` evaluates eq. 20 in single precision (about three times cheaper), to
        within a bound of the double-precision values: for ``expected_detection_bounds``, never for results.
        ``within`` (rows, cols) cuts the box down to those cells (the caller's belief is zero elsewhere).
        """
        e = np.atleast_1d(np.asarray(east_m, float))
        n = np.atleast_1d(np.asarray(north_m, float))
        radius = self.footprint_radius_m(altitude_m)
        rows, cols = grid.box(e, n, radius) if within is None else within
        cx, cy = grid.centers_east()[cols], grid.centers_north()[rows]
        dx2 = ((cx[None, :] - e[:, None]) ** 2).astype(dtype, copy=False)
        dy2 = ((cy[None, :] - n[:, None]) ** 2).astype(dtype, copy=False)
        p: np.ndarray = np.empty((len(e), len(cy), len(cx)), dtype)
        # a few positions at a time: their arrays stay in cache (a third faster than all at once),
        # and each numpy call is long enough to let other planning threads run meanwhile
        with np.errstate(divide="ignore", over="ignore"):  # d -> 0 as in p_detect_at_distance
            for k in range(0, len(e), _POSITIONS_PER_PASS):
                block = slice(k, k + _POSITIONS_PER_PASS)
                self._eq20_into(p[block], dy2[block], dx2[block], altitude_m, radius)
        return Window(rows=rows, cols=cols, dx_m=cx - e[0], dy_m=cy - n[0]), p

    def likelihood(self, grid: Grid, east_m: float, north_m: float, altitude_m: float,
                   detected: bool) -> Likelihood:
        """p(z | x) of eq. 3 for a detection (P_D) or a no-detection (1 - P_D) observation."""
        w, p = self.window_p_detect(grid, east_m, north_m, altitude_m)
        return likelihood_from_p_detect(w, p, detected)

    def expected_detection_bounds(self, grid: Grid, pdf: np.ndarray, east_m: ArrayLike, north_m: ArrayLike,
                                  altitude_m: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) with lo <= sum(pdf * P_D) <= hi at each of K positions, where the sum is what the
        float64 evaluation (``window_p_detect_many``) gives; from eq. 20 in float32, about twice as
        cheap. None when float32 could underflow or overflow for this sensor (no bound then).

        Each float32 value is within ``rel`` of the float64 one (``_float32_error``); the terms are
        non-negative, so their sum is within ``rel`` too, plus the sum's own round-off; except that a
        cell whose d^2 lies within round-off of the footprint's edge may be kept by one precision
        and dropped by the other: such cells are counted (at most, from their positions: in almost
        every step none) and their worst case, ``edge`` times the largest belief in the box each,
        is added to the bracket."""
        err = _float32_error(self, float(altitude_m))
        if err is None:
            return None
        rel, edge = err
        e = np.atleast_1d(np.asarray(east_m, float))
        n = np.atleast_1d(np.asarray(north_m, float))
        # eq. 20 only where the belief holds mass: the box around the window's non-zero cells (a
        # vehicle at the edge of a belief's support, or beyond it, pays for the part that counts)
        support = _nonzero_box(pdf, *grid.box(e, n, self.footprint_radius_m(altitude_m)))
        if support is None:
            return np.zeros(len(e)), np.zeros(len(e))
        w, p = self.window_p_detect_many(grid, e, n, altitude_m, dtype=np.float32, within=support)
        window = pdf[w.rows, w.cols]
        top = float(window.max())
        if top < 1e-290:  # 1 / top would overflow: no bound (the caller scores exactly)
            return None
        # The belief scaled to [0, 1] in float32 (one more u; a value below float32's normal range
        # after scaling, and a product that falls there, is off by at most tiny * top per cell),
        # summed in float32 along each row (c non-negative terms: within (c + 1) u), the rows' sums
        # in float64.
        scaled = np.empty(window.shape, np.float32)
        np.multiply(window, 1.0 / top, out=scaled, casting="unsafe")
        s = top * np.einsum("kij,ij->ki", p, scaled).sum(axis=1, dtype=np.float64)
        rel += 2.0 * (p.shape[2] + 2) * 2.0**-24
        slack = np.full(len(e), 2.0 * window.size * float(np.finfo(np.float32).tiny) * top)
        edge_cells = self._edge_cells(grid, w, e, n, float(altitude_m))
        if edge_cells.any():
            slack += edge * top * edge_cells
        return s * (1.0 - rel) - slack, s * (1.0 + rel) + slack

    def _edge_cells(self, grid: Grid, w: Window, e: np.ndarray, n: np.ndarray, altitude_m: float) -> np.ndarray:
        """Per position, how many cells of the box (at most) have a d^2 within 16 float32 round-offs of
        the footprint's edge (both precisions' d^2 are within 4 of the exact sum). In each row such
        cells have |dx| in a narrow interval [a, b]: the columns on either side are counted from
        their positions, all rows and positions at once (widened a little: counting too many is safe)."""
        radius = self.footprint_radius_m(altitude_m)
        h2 = altitude_m * altitude_m
        threshold = radius * radius + h2
        band = 16 * 2.0**-24 * threshold
        cx, cy = grid.centers_east()[w.cols], grid.centers_north()[w.rows]
        rest = threshold - ((cy[None, :] - n[:, None]) ** 2 + h2)          # (K, rows): the dx^2 on the edge
        near = rest + band >= 0
        a = np.sqrt(np.clip(rest - band, 0.0, None)) * (1 - 1e-9) - 1e-9 * grid.cell_m
        b = np.sqrt(np.clip(rest + band, 0.0, None)) * (1 + 1e-9) + 1e-9 * grid.cell_m
        last = len(cx) - 1
        counts = np.zeros(rest.shape, dtype=np.int64)
        for lo, hi in ((a, b), (-b, -a)):  # east of the position, then west of it
            first = np.ceil((e[:, None] + lo - cx[0]) / grid.cell_m).clip(0, last + 1)
            end = np.floor((e[:, None] + hi - cx[0]) / grid.cell_m).clip(-1, last)
            counts += np.maximum(end - first + 1, 0).astype(np.int64)
        total: np.ndarray = np.where(near, counts, 0).sum(axis=1)
        return total


def _nonzero_box(pdf: np.ndarray, rows: slice, cols: slice) -> tuple[slice, slice] | None:
    """The smallest (rows, cols) within these holding every non-zero cell of ``pdf`` there; None if none."""
    block = pdf[rows, cols]
    r = np.flatnonzero(block.any(axis=1))
    if r.size == 0:
        return None
    c = np.flatnonzero(block[r[0]:r[-1] + 1].any(axis=0))
    r0, c0 = rows.start + int(r[0]), cols.start + int(c[0])
    return slice(r0, rows.start + int(r[-1]) + 1), slice(c0, cols.start + int(c[-1]) + 1)


# The sensor models a mission can name by kind. A model added here is built from its
# dataclass fields (numbers), which its __post_init__ validates.
SENSOR_KINDS: dict[str, type[Sensor]] = {"range_detection": RangeDetectionSensor}


def register_sensor(kind: str, cls: type[Sensor]) -> None:
    """Make a sensor model available to missions as ``kind``; a kind is registered once."""
    if kind in SENSOR_KINDS and SENSOR_KINDS[kind] is not cls:
        raise ValueError(f"sensor kind {kind!r} is already registered ({SENSOR_KINDS[kind].__name__})")
    SENSOR_KINDS[kind] = cls


@lru_cache(maxsize=256)
def _footprint_radius(sensor: RangeDetectionSensor, altitude_m: float) -> float:
    # Eq. 20 is strictly decreasing in d (d^-4 and exp(-2 alpha d) both are): bracket, then bisect.
    lo, hi = 0.0, max(sensor.d_std_m, altitude_m, 1.0)
    while float(sensor.p_detect_at_distance(math.hypot(altitude_m, hi))) > sensor.min_p_detect:
        lo, hi = hi, hi * 2.0
        if hi > 1e7:
            break
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if float(sensor.p_detect_at_distance(math.hypot(altitude_m, mid))) > sensor.min_p_detect:
            lo = mid
        else:
            hi = mid
    radius = hi
    if sensor.max_ground_range_m is not None:
        radius = min(radius, sensor.max_ground_range_m)
    return radius


@lru_cache(maxsize=256)
def _needs_clip(sensor: RangeDetectionSensor, altitude_m: float) -> bool:
    return bool(sensor.p_detect_at_distance(altitude_m) >= 1.0)


@lru_cache(maxsize=256)
def _float32_error(sensor: RangeDetectionSensor, altitude_m: float) -> tuple[float, float] | None:
    """(rel, edge): each float32 eq. 20 value p32 of a cell the float64 evaluation keeps satisfies
    |p32 - p64| <= rel * p64; a cell the two precisions keep differently has P_D <= edge. None when
    float32 could underflow or overflow. The budget, in units u = 2^-24 (float32 round-off), per
    value: d^2 from three rounded non-negative terms, 3u; sqrt, +1u; x = -2 alpha d, +2u (that
    relative error times |x| becomes exp's relative error); numpy's float32 exp, 8u (measured at
    most 3.6u on this machine's AVX-512 build); d^4, division and scale, 9u; float64's own
    round-off is far below. Doubled for margin."""
    radius = sensor.footprint_radius_m(altitude_m)
    d_max = math.hypot(altitude_m, radius)
    x_max = 2.0 * sensor.alpha_per_m * d_max
    tiny, huge = float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max)
    if 0.0 < sensor.alpha_per_m < 1e6 * tiny:  # -2 alpha would round to 0 in float32 (inf * 0)
        return None
    if math.exp(-x_max) < 1e6 * tiny or sensor._scale() > 1e-6 * huge or d_max**4 > 1e-6 * huge:
        return None
    if float(sensor.p_detect_at_distance(d_max)) < 1e6 * tiny:
        return None
    u = 2.0**-24
    rel = 2.0 * ((3 + 1 + 2) * (1.0 + x_max) + 8 + 9) * u
    edge = float(sensor.p_detect_at_distance(d_max * (1.0 - 1e-6)))
    return rel, edge
