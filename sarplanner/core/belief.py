"""The target belief on the grid: prediction (eq. 2) and Bayes update (eqs. 3-4).

``Belief.pdf[iy, ix]`` is the probability mass of the target being in cell (iy, ix) (a density
times the cell area). ``outside_mass`` is the probability that the target has drifted off the
grid: it is kept, not renormalised away, so ``pdf.sum() + outside_mass == 1`` always and the
search statistics stay honest. Mass outside is never observed by a sensor (no detection
there has likelihood 1, a detection likelihood 0) and does not drift back in.

Operations return new values; a ``Belief`` is never modified in place.
"""

from __future__ import annotations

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


class Predictor:
    """Eq. 2 for one grid, motion model and step: linear convolution with the motion kernel by
    real FFTs. The padded shape and the kernel's FFT are computed once, here."""

    def __init__(self, grid: Grid, kernel: np.ndarray | None):
        self.grid = grid
        self.kernel = kernel
        if kernel is None:
            return
        ky, kx = kernel.shape
        if ky % 2 == 0 or kx % 2 == 0:
            raise ValueError("motion kernels must have odd sides (centred)")
        self._ry, self._rx = ky // 2, kx // 2
        self._shape = (scipy.fft.next_fast_len(grid.ny + ky - 1, real=True),
                       scipy.fft.next_fast_len(grid.nx + kx - 1, real=True))
        self._kernel_fft = scipy.fft.rfft2(kernel, s=self._shape)

    def predict(self, belief: Belief) -> Belief:
        """p(x_k | z_{1:k-1}) = sum over x_{k-1} of p(x_k | x_{k-1}) p(x_{k-1} | z_{1:k-1})."""
        if self.kernel is None:
            return belief
        ny, nx = self.grid.shape
        # rfft2 zero-pads to the padded shape itself: a linear, not circular, convolution
        full = scipy.fft.irfft2(scipy.fft.rfft2(belief.pdf, s=self._shape) * self._kernel_fft, s=self._shape)
        out = full[self._ry:self._ry + ny, self._rx:self._rx + nx]
        np.maximum(out, 0.0, out=out)  # FFT round-off leaves tiny negatives
        lost = max(0.0, float(belief.pdf.sum() - out.sum()))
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
    before = float(pdf.sum()) + outside  # 1 up to round-off from the prediction's FFTs
    for lk in likelihoods:
        w = lk.window
        if lk.outside == 1.0:
            if not w.empty:
                pdf[w.rows, w.cols] *= lk.values
        else:
            block = pdf[w.rows, w.cols] * lk.values
            pdf *= lk.outside
            pdf[w.rows, w.cols] = block
            outside *= lk.outside
    after = float(pdf.sum()) + outside
    if after <= 0.0:
        raise ValueError("the observations have zero likelihood under the belief "
                         "(a detection where the belief has no mass?)")
    pdf /= after
    return Belief(grid=belief.grid, pdf=pdf, outside_mass=outside / after), after / before
