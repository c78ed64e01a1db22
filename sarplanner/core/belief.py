"""The target belief on the grid: prediction (eq. 2) and Bayes update (eqs. 3-4).

``Belief.pdf[iy, ix]`` is the probability mass of the target being in cell (iy, ix) (a density
times the cell area). ``outside_mass`` is the probability that the target has drifted off the
grid: it is kept, not renormalised away, so ``pdf.sum() + outside_mass == 1`` always and the
search statistics stay honest. Mass outside is never observed by a sensor (no detection
there has likelihood 1, a detection likelihood 0) and does not drift back in.

Operations return new values; a ``Belief`` is never modified in place.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft

from sarplanner.core.grid import Grid
from sarplanner.core.sensor import Likelihood


@dataclass(frozen=True, slots=True, kw_only=True)
class Belief:
    grid: Grid
    pdf: np.ndarray
    outside_mass: float = 0.0

    def __post_init__(self) -> None:
        if self.pdf.shape != self.grid.shape:
            raise ValueError(f"pdf shape {self.pdf.shape} does not match grid {self.grid.shape}")

    @classmethod
    def from_density(cls, grid: Grid, density: np.ndarray) -> Belief:
        """Normalise a non-negative array over the grid into a belief (mass 1 on the grid)."""
        d = np.asarray(density, dtype=float)
        total = d.sum()
        if d.shape != grid.shape or not np.isfinite(total) or total <= 0 or (d < 0).any():
            raise ValueError("a prior needs a finite, non-negative array of the grid's shape "
                             "with positive total mass")
        return cls(grid=grid, pdf=d / total)

    def entropy_nats(self) -> float:
        """Shannon entropy of the cell masses (the off-grid mass counts as one more cell)."""
        p = self.pdf[self.pdf > 0]
        h = -float(np.sum(p * np.log(p)))
        if self.outside_mass > 0:
            h -= self.outside_mass * float(np.log(self.outside_mass))
        return h

    def mean_m(self) -> tuple[float, float]:
        """Mean (east, north) of the on-grid mass."""
        m = self.pdf.sum()
        e = float(self.pdf.sum(axis=0) @ self.grid.centers_east() / m)
        n = float(self.pdf.sum(axis=1) @ self.grid.centers_north() / m)
        return e, n


NEGLIGIBLE = 1e-18
"""A predicted cell holding less than this fraction of the mass on the grid is set to zero (its
mass counts as lost off the grid, like any mass the prediction does not keep): that is below the
FFT's own round-off, where today's value is noise anyway, and the zeros let the next prediction
run over only the part of the grid that holds mass."""


FFT_WORKERS = 1
"""Threads per FFT of the prediction. One: on this 2-core machine (``bench/fft_workers.py``) a
second thread cut the prediction's wall time by 3-12 % from 400 x 400 to 1000 x 1000 cells (and
made 200 x 200 slower) for 26-35 % more CPU time, and the prediction shares the machine with the
planner, the links and, in a bundled run, the fleet. scipy.fft gives the same numbers for any
count."""


ZERO_EVIDENCE = 1e-300
"""An evidence p(z_k | z_{1:k-1}) at or below this is taken as zero: normalising by it (a subnormal
float, say) would give a posterior of round-off."""


class KernelSpectra:
    """A convolution kernel's real FFT for the few padded shapes in use (the least recently used
    out beyond ``keep``); safe to share between threads."""

    def __init__(self, kernel: np.ndarray, *, workers: int = FFT_WORKERS, keep: int = 8):
        self.kernel = kernel
        self.workers = workers
        self._keep = keep
        self._spectra: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def __call__(self, shape: tuple[int, int]) -> np.ndarray:
        with self._lock:
            hit = self._spectra.get(shape)
            if hit is None:
                hit = self._spectra[shape] = scipy.fft.rfft2(self.kernel, s=shape, workers=self.workers)
                if len(self._spectra) > self._keep:
                    self._spectra.popitem(last=False)
            else:
                self._spectra.move_to_end(shape)
            return hit


class Predictor:
    """Eq. 2 for one grid, motion model and step: linear convolution with the motion kernel by
    real FFTs (``workers`` threads, ``FFT_WORKERS`` unless asked).

    Only the bounding box of the cells holding mass is transformed, zero-padded to a size that
    is fast for the FFT, and only that box grown by the kernel's radius can receive mass: a
    window that follows a drifting target instead of the whole grid. The kernel's FFT is kept
    for the few padded shapes in use."""

    def __init__(self, grid: Grid, kernel: np.ndarray | None, *, workers: int = FFT_WORKERS):
        self.grid = grid
        self.kernel = kernel
        self.workers = workers
        if kernel is None:
            return
        ky, kx = kernel.shape
        if ky % 2 == 0 or kx % 2 == 0:
            raise ValueError("motion kernels must have odd sides (centred)")
        self._ry, self._rx = ky // 2, kx // 2
        self._kernel_fft = KernelSpectra(kernel, workers=workers)

    def predict(self, belief: Belief) -> Belief:
        """p(x_k | z_{1:k-1}) = sum over x_{k-1} of p(x_k | x_{k-1}) p(x_{k-1} | z_{1:k-1})."""
        if self.kernel is None:
            return belief
        pdf = belief.pdf
        ny, nx = self.grid.shape
        ry, rx = self._ry, self._rx
        if pdf[0].any() and pdf[-1].any() and pdf[:, 0].any() and pdf[:, -1].any():
            r0, r1, c0, c1 = 0, ny, 0, nx  # mass on every edge: the box is the grid
        else:
            rows = np.flatnonzero(pdf.any(axis=1))
            if rows.size == 0:  # nothing on the grid
                return belief
            r0, r1 = int(rows[0]), int(rows[-1]) + 1
            cols = np.flatnonzero(pdf[r0:r1].any(axis=0))
            c0, c1 = int(cols[0]), int(cols[-1]) + 1
        # a box smaller than the grid is padded to a multiple of 16 first, so that a slowly
        # growing box reuses the kernel's FFT for several steps
        shape = (scipy.fft.next_fast_len(min(-(-(r1 - r0 + 2 * ry) // 16) * 16, ny + 2 * ry), real=True),
                 scipy.fft.next_fast_len(min(-(-(c1 - c0 + 2 * rx) // 16) * 16, nx + 2 * rx), real=True))
        box = pdf[r0:r1, c0:c1]
        mass = float(box.sum())
        # rfft2 zero-pads to the padded shape itself: a linear, not circular, convolution;
        # full[i, j] is the prediction for cell (r0 - ry + i, c0 - rx + j)
        full = scipy.fft.irfft2(scipy.fft.rfft2(box, s=shape, workers=self.workers) * self._kernel_fft(shape),
                                s=shape, workers=self.workers)
        o_r0, o_r1, o_c0, o_c1 = max(0, r0 - ry), min(ny, r1 + ry), max(0, c0 - rx), min(nx, c1 + rx)
        block = full[o_r0 - r0 + ry:o_r1 - r0 + ry, o_c0 - c0 + rx:o_c1 - c0 + rx]
        block[block < NEGLIGIBLE * mass] = 0.0  # round-off, negatives included
        if (o_r0, o_r1, o_c0, o_c1) == (0, ny, 0, nx):
            out = block
        else:
            out = np.zeros(self.grid.shape)
            out[o_r0:o_r1, o_c0:o_c1] = block
        lost = max(0.0, mass - float(block.sum()))
        return Belief(grid=self.grid, pdf=out, outside_mass=belief.outside_mass + lost)


def update(belief: Belief, likelihoods: Sequence[Likelihood]) -> tuple[Belief, float]:
    """Eqs. 3-4: multiply by every likelihood of the step, normalise, and return the evidence.

    The evidence is the mass kept by the likelihoods relative to the mass before,
    p(z_k | z_{1:k-1}); for a step of no-detections it is q_k of eq. 6 (exactly 1 with no
    observations). Likelihoods are applied in the order given, so callers that need
    bit-identical results across nodes pass them in a canonical order.
    """
    if not likelihoods:
        return belief, 1.0
    pdf = belief.pdf.copy()
    outside = belief.outside_mass
    on_grid = float(pdf.sum())
    before = on_grid + outside  # 1 up to round-off from the prediction's FFTs
    # One pass over each observation's window. While the windows are small against the grid the
    # mass on the grid is kept up to date from each window's sums before and after (no second
    # full-grid sum); many large windows cost more in window sums than one sum of the grid.
    running = 2 * sum(lk.values.size for lk in likelihoods) < pdf.size
    for lk in likelihoods:
        w = lk.window
        if lk.outside == 1.0:
            if not w.empty:
                block = pdf[w.rows, w.cols]
                if running:
                    kept = float(block.sum())
                    block *= lk.values
                    on_grid += float(block.sum()) - kept
                else:
                    block *= lk.values
        else:
            block = pdf[w.rows, w.cols] * lk.values
            if lk.outside == 0.0:  # a detection: nothing outside its window survives
                pdf.fill(0.0)
                pdf[w.rows, w.cols] = block
                on_grid = float(block.sum())
            else:
                pdf *= lk.outside
                pdf[w.rows, w.cols] = block
                on_grid = float(pdf.sum())
            outside *= lk.outside
    if not running:
        on_grid = float(pdf.sum())
    if on_grid <= 1e-9 * before:  # little left: count it exactly (the running sum's round-off would show)
        on_grid = float(pdf.sum())
    after = on_grid + outside
    if after <= ZERO_EVIDENCE:
        raise ValueError("the observations have zero likelihood under the belief "
                         "(a detection where the belief has no mass?)")
    pdf /= after
    return Belief(grid=belief.grid, pdf=pdf, outside_mass=outside / after), after / before
