"""Statistics over many trajectories, settled samples only, with the counts beside them.

One definition for every caller (Monte-Carlo, compare, the tuner's held-out check and its
per-step progress): a statistic over settling time, effort or peak |u| is taken over the
samples that settled, and is None, with ``settled == 0`` saying why, when none did.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fxt_jax.sim.metrics import Status


def _or_none(fn, values):
    return float(fn(values)) if values.size else None


@dataclasses.dataclass(frozen=True)
class Statistics:
    """Counts by status and settled-only statistics of a batch of trajectories.

    Attributes:
      count, settled, not_settled, diverged: samples in all and by status.
      worst_settling_time, median_settling_time, p95_settling_time, mean_settling_time: over
        settled samples [s]; None when none settled.
      median_effort, max_effort: integral of u^2 over settled samples; None when none settled.
      max_peak_u: the largest peak |u| of a settled sample; None when none settled.
    """

    count: int
    settled: int
    not_settled: int
    diverged: int
    worst_settling_time: float | None
    median_settling_time: float | None
    p95_settling_time: float | None
    mean_settling_time: float | None
    median_effort: float | None
    max_effort: float | None
    max_peak_u: float | None

    @property
    def fraction_settled(self) -> float:
        return self.settled / self.count if self.count else 0.0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def settled_statistics(summary) -> Statistics:
    """:class:`Statistics` of a batch ``summary`` (a :class:`fxt_jax.sim.metrics.Summary`
    whose leaves have a leading sample axis: ``BatchResult.summary`` or a vmapped rollout's)."""
    status = np.asarray(summary.status)
    settled = status == Status.SETTLED
    st = np.asarray(summary.settling_time)[settled]
    effort = np.asarray(summary.effort)[settled]
    peak = np.asarray(summary.peak_u)[settled]
    return Statistics(
        count=int(status.size),
        settled=int(settled.sum()),
        not_settled=int(np.sum(status == Status.NOT_SETTLED)),
        diverged=int(np.sum(status == Status.DIVERGED)),
        worst_settling_time=_or_none(np.max, st),
        median_settling_time=_or_none(np.median, st),
        p95_settling_time=_or_none(lambda a: np.percentile(a, 95), st),
        mean_settling_time=_or_none(np.mean, st),
        median_effort=_or_none(np.median, effort),
        max_effort=_or_none(np.max, effort),
        max_peak_u=_or_none(np.max, peak),
    )


def distribution(values) -> dict | None:
    """max, p95, median, mean, min of ``values`` (None when empty)."""
    values = np.asarray(values, np.float64)
    if values.size == 0:
        return None
    return {
        "max": float(np.max(values)),
        "p95": float(np.percentile(values, 95)),
        "median": float(np.median(values)),
        "mean": float(np.mean(values)),
        "min": float(np.min(values)),
    }
