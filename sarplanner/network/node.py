"""A search node (the paper's figure 1): its own belief, fed by every vehicle's observations.

Per step k the node (1) predicts its posterior from k-1 to k (eq. 2), (2) lets its controller
plan on that prediction, (3) applies every observation of step k it holds, once each, in the
canonical order (eqs. 3-4), and records q_k, the probability that every sensor missed (eq. 6).
Nodes that hold the same observations hold bit-identical beliefs.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from sarplanner.core.belief import Belief, Predictor, update
from sarplanner.core.sensor import Likelihood
from sarplanner.network.observation import LikelihoodCache, Observation, canonical_order


def no_detection_q(belief: Belief, likelihoods: list[Likelihood]) -> float:
    """q_k of eq. 6: the probability that all sensors miss, whatever they actually reported."""
    misses = [lk if lk.outside == 1.0 else Likelihood(window=lk.window, values=1.0 - lk.values, outside=1.0)
              for lk in likelihoods]
    _, q = update(belief, misses)
    return q


class SearchNode:
    def __init__(self, name: str, prior: Belief, predictor: Predictor, likelihoods: LikelihoodCache, *,
                 track_contributions: bool = False):
        self.name = name
        self.belief = prior          # posterior at self.step (or the prediction, between phases)
        self.step = 0
        self._predictor = predictor
        self._likelihoods = likelihoods
        self._inbox: dict[int, dict[tuple[str, int], Observation]] = defaultdict(dict)
        self._applied: set[tuple[str, int]] = set()
        self.q_history: list[float] = []
        self.contributions: dict[str, float] = {}  # sender -> 1 - q_k^i, when tracked
        self._track_contributions = track_contributions
        self.detections: list[Observation] = []

    def receive(self, obs: Observation) -> None:
        """Take an observation from the network; duplicates (same id) are ignored."""
        if obs.id in self._applied:
            return
        self._inbox[obs.step].setdefault(obs.id, obs)

    def predict(self) -> Belief:
        """Advance the belief from step k to k + 1 (eq. 2) and return the prediction."""
        self.belief = self._predictor.predict(self.belief)
        self.step += 1
        return self.belief

    def apply_observations(self) -> float:
        """Apply the held observations of the current step (eqs. 3-4); returns q_k."""
        pending = canonical_order(self._inbox.pop(self.step, {}).values())
        grid = self.belief.grid
        lks = [self._likelihoods.likelihood(o, grid) for o in pending]
        predicted = self.belief
        if self._track_contributions:
            self.contributions = {o.sender: _detect_mass(predicted, lk)
                                  for o, lk in zip(pending, lks, strict=True)}
        posterior, evidence = update(predicted, lks)
        detected = [o for o in pending if o.detected]
        q = evidence if not detected else no_detection_q(predicted, lks)
        self.detections.extend(detected)
        self.belief = posterior
        self._applied.update(o.id for o in pending)
        self.q_history.append(q)
        return q


def _detect_mass(belief: Belief, lk: Likelihood) -> float:
    """This sensor's own conditional detection probability, 1 - q_k^i, whatever it reported."""
    w = lk.window
    p_detect = lk.values if lk.outside == 0.0 else 1.0 - lk.values
    return float(np.einsum("ij,ij->", belief.pdf[w.rows, w.cols], p_detect))
