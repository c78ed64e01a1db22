"""A search node (the paper's figure 1): its own belief, fed by every vehicle's observations.

Per step k the node predicts its posterior from k-1 to k (eq. 2), lets its controller plan on
that prediction, then applies every observation of step k that it holds, once each, in the
canonical order (eqs. 3-4), recording q_k, the probability that every sensor missed (eq. 6).
Nodes that hold the same observations hold bit-identical beliefs.

Late observations (lost and re-sent, delayed, healed partitions) are applied exactly by
re-filtering: from the newest checkpoint of the posterior before the late step, the node
predicts and updates forward again with everything it now holds, in the same canonical order.
Memory stays bounded however long the search: a checkpoint is a reference to a posterior the
node computed anyway (beliefs are immutable, nothing is copied), one every ``checkpoint_every``
steps, only for the last ``history_steps`` steps, plus the prior (shared by every node).
For a stationary target the prediction is the identity, so an observation older than every
checkpoint is still applied exactly, by re-filtering from the prior (slow, but rare and exact).
For a drifting target such an observation is kept in the log (peers may still ask for it) but
not applied, and counted in ``too_late``. ``history_steps=0`` keeps no checkpoint at all, for a
node that no observation can reach late (one shared belief behind reliable links).
"""

from __future__ import annotations

import numpy as np

from sarplanner.core.belief import Belief, Predictor, update
from sarplanner.core.sensor import Likelihood
from sarplanner.network.log import ObservationLog
from sarplanner.network.observation import Entry, LikelihoodCache, Observation, OperatorInput, canonical_order


def no_detection_q(belief: Belief, likelihoods: list[Likelihood]) -> float:
    """q_k of eq. 6: the probability that all sensors miss, whatever they actually reported."""
    misses = [lk if lk.outside == 1.0 else Likelihood(window=lk.window, values=1.0 - lk.values, outside=1.0)
              for lk in likelihoods]
    _, q = update(belief, misses)
    return q


class SearchNode:
    def __init__(self, name: str, prior: Belief, predictor: Predictor, likelihoods: LikelihoodCache, *,
                 track_contributions: bool = False, checkpoint_every: int = 5, history_steps: int = 60):
        if checkpoint_every < 1 or history_steps < 0:
            raise ValueError("need checkpoint_every >= 1 and history_steps >= 0")
        self.name = name
        self.log = ObservationLog()
        self.step = 0                # the posterior `belief` is at this step
        self.belief = prior
        self.q_history: list[float] = []
        self.contributions: dict[str, float] = {}  # sender -> 1 - q_k^i at the last step, when tracked
        self.too_late: set[tuple[str, int]] = set()
        self.refilters = 0
        self._predictor = predictor
        self._likelihoods = likelihoods
        self._track_contributions = track_contributions
        self._checkpoint_every = checkpoint_every
        self._history_steps = history_steps
        self._stationary = predictor.kernel is None
        self._checkpoints: dict[int, Belief] = {0: prior}
        self._prediction: Belief | None = None
        self._late: list[Entry] = []  # arrived after their step was finalised, not yet re-filtered

    @property
    def checkpoint_steps(self) -> list[int]:
        """The steps whose posterior is kept for re-filtering (bounded: see the module docstring)."""
        return sorted(self._checkpoints)

    # -- network side -----------------------------------------------------------------------
    def receive(self, obs: Entry) -> bool:
        """Take an observation (or an operator input) from the network; False for a duplicate (same id)."""
        if not self.log.add(obs):
            return False
        if obs.step <= self.step:
            self._late.append(obs)
        return True

    # -- filter side ------------------------------------------------------------------------
    def predict(self) -> Belief:
        """The belief predicted to the next step (eq. 2), on everything held so far."""
        self._catch_up()
        if self._prediction is None:
            self._prediction = self._predictor.predict(self.belief)
        return self._prediction

    def apply_observations(self) -> float:
        """Finalise the next step: apply its observations (eqs. 3-4); returns q_k."""
        predicted = self.predict()
        self.step += 1
        self.belief, q = self._filter_step(predicted, self.step, track=self._track_contributions)
        self.q_history.append(q)
        self._prediction = None
        self._keep_checkpoint(self.step)
        return q

    def catch_up(self) -> None:
        """Re-filter now for any late observations (otherwise done lazily at the next step)."""
        self._catch_up()

    def _filter_step(self, predicted: Belief, step: int, *, track: bool) -> tuple[Belief, float]:
        entries = canonical_order(self.log.at_step(step))
        pending = [e for e in entries if isinstance(e, Observation)]
        grid = predicted.grid
        lks = [self._likelihoods.likelihood(o, grid) for o in pending]
        if track:
            self.contributions = {o.sender: _detect_mass(predicted, lk) for o, lk in zip(pending, lks, strict=True)}
        posterior, evidence = update(predicted, lks)
        q = evidence if not any(o.detected for o in pending) else no_detection_q(predicted, lks)
        for e in entries:  # the operator's inputs of the step, after the vehicles' (core/reports.py)
            if isinstance(e, OperatorInput):
                posterior = e.report.apply(posterior)
        return posterior, q

    def _keep_checkpoint(self, step: int) -> None:
        if step % self._checkpoint_every == 0:
            self._checkpoints[step] = self.belief
        oldest = step - self._history_steps
        for s in [s for s in self._checkpoints if 0 < s < oldest]:
            del self._checkpoints[s]
        if not self._stationary and oldest > 0:  # a drifting prior is no use beyond the history
            self._checkpoints.pop(0, None)

    def _catch_up(self) -> None:
        if not self._late:
            return
        first = min(o.step for o in self._late)
        usable = [s for s in self._checkpoints if s < first]
        if usable:
            start = max(usable)
        else:  # older than every checkpoint (drifting target only): keep, but do not apply
            start = min(self._checkpoints, default=self.step)
            self.too_late.update(o.id for o in self._late if o.step <= start)
        self._late = []
        if start >= self.step:
            return
        self.refilters += 1
        belief = self._checkpoints[start]
        for s in range(start + 1, self.step + 1):
            belief, q = self._filter_step(self._predictor.predict(belief), s,
                                          track=self._track_contributions and s == self.step)
            self.q_history[s - 1] = q
            if s in self._checkpoints:
                self._checkpoints[s] = belief
        self.belief = belief
        self._prediction = None


def _detect_mass(belief: Belief, lk: Likelihood) -> float:
    """This sensor's own conditional detection probability, 1 - q_k^i, whatever it reported."""
    w = lk.window
    p_detect = lk.values if lk.outside == 0.0 else 1.0 - lk.values
    return float(np.einsum("ij,ij->", belief.pdf[w.rows, w.cols], p_detect))
