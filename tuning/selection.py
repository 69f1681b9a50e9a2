"""The selection phase: the gradient phase's result, checked and refined on the exact metric.

The gradient phase keeps the step whose smooth loss was lowest on that step's own fresh
batch: a noisy choice, made on a surrogate. Before the held-out check, a few candidates
meet a validation batch of their own (fresh initial states, and fresh scenario draws under a
scenario, drawn apart from the training batches and the held-out set; from a file or a grid,
which are not drawn, a seeded subset of its rows, which training and the held-out check use
too) over the training horizon:

* the gradient phase's best step (candidate 0), its last step and the stage's start;
* Gaussian perturbations of the best step in the tuner's unconstrained space (standard
  deviation :data:`SPREAD`, about 20% on the log-scaled keys);
* for a baseline, every point of its textbook grid (``tuning.textbook``), so that what the
  tuner returns ranks on this batch at least as high as the best an engineer's table gives.

They are ranked by what the held-out check judges first: the number of validation states
that settle, more first; then by the global phase's exact cost
(``tuning.global_phase.exact_costs``), aggregated as the objective aggregates. Ties go to the
lower index, so the gradient phase's best is kept unless another candidate does better. The
held-out check that follows is unaffected by the choice: its states and draws were not seen.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from tuning.global_phase import scores

VALIDATION_STATES = 512  # the validation batch: as many states as the held-out check, at most this
SPREAD = 0.2  # standard deviation of the perturbations in the unconstrained space
FIXED = ("the gradient phase's best step", "the gradient phase's last step", "the stage's start")


class Selection(NamedTuple):
    """What :func:`select` found.

    Attributes:
      best: the unconstrained parameters of the chosen candidate (dict of arrays).
      labels: what each candidate is (:data:`FIXED`, then ``perturbation k``).
      index: the chosen candidate's index.
      scores: the exact aggregate cost of each candidate on the validation batch.
      settled: how many validation states each candidate settled.
      states: the validation batch's size.
      evaluations: trajectories simulated, in whole-horizon equivalents.
      seconds: wall time.
    """

    best: dict
    labels: tuple
    index: int
    scores: np.ndarray
    settled: np.ndarray
    states: int
    evaluations: int
    seconds: float

    def record(self) -> dict:
        """JSON-ready summary for provenance and the report."""
        return {
            "candidates": len(self.labels),
            "chosen": self.labels[self.index],
            "validation_states": self.states,
            "chosen_settled": f"{int(self.settled[self.index])}/{self.states}",
            "chosen_score": float(self.scores[self.index]),
            "gradient_best_settled": f"{int(self.settled[0])}/{self.states}",
            "gradient_best_score": float(self.scores[0]),
            "evaluations": self.evaluations,
            "seconds": round(self.seconds, 1),
        }


def candidates(best: dict, last: dict, start: dict, count: int, seed: int, grid=(None, ())):
    """(unconstrained parameters with a leading candidate axis, labels): the module
    docstring's list, ``count`` in all (at least the three fixed ones), then the textbook
    grid ``grid`` (``tuning.textbook.candidates``: stacked parameters and their labels)."""
    rng = np.random.default_rng([seed, 5])
    extra = max(0, count - len(FIXED))
    out = {}
    for k, v in best.items():
        v = np.asarray(v, np.float64)
        draws = v[None] + SPREAD * rng.standard_normal((extra,) + v.shape)
        fixed = [v, np.asarray(last[k], np.float64), np.asarray(start[k], np.float64)]
        out[k] = np.concatenate([np.stack(fixed), np.clip(draws, -30.0, 30.0)])
    labels = FIXED + tuple(f"perturbation {i + 1}" for i in range(extra))
    points, names = grid
    if points is not None:
        out = {k: np.concatenate([v, np.asarray(points[k], np.float64)]) for k, v in out.items()}
        labels += tuple(names)
    return out, labels


def select(base, obj, zs: dict, labels: tuple, x0s, world, keep_ratio) -> Selection:
    """Score the candidates ``zs`` (unconstrained, relative to ``base``) on the validation
    states ``x0s`` with their scenario ``world`` and return the :class:`Selection` (ranking
    in the module docstring)."""
    started = time.perf_counter()
    cost, settled = scores(base, obj.replace(checkpoint="none"), zs, x0s, world, keep_ratio)
    index = int(np.lexsort((np.arange(cost.size), cost, -settled))[0])
    return Selection(
        best={k: np.asarray(v[index]) for k, v in zs.items()},
        labels=labels,
        index=index,
        scores=cost,
        settled=settled,
        states=len(x0s),
        evaluations=int(cost.size * len(x0s)),
        seconds=time.perf_counter() - started,
    )
