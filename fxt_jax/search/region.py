"""The region of attraction as a certificate-style statement, found by search.

"Settles within T_max for every ||x0|| <= R; no counterexample in N evaluations": the
falsifier (:func:`fxt_jax.search.falsify.falsify`) searches balls for a state that does not
settle within the horizon, and a bisection on the radius shrinks the ball until no
counterexample is found.
Each step searches only the shell between the radius already certified and the new one
(the inside has been searched), so the budget goes where the boundary is. Every failure
found sets the upper bound to its own norm, so the reported counterexample is the
smallest-norm failure the search met; the worst settling time inside is the worst over
the shells searched. This is a search, not a proof: the budget spent
is part of the statement.
"""

from __future__ import annotations

import dataclasses
import math

from fxt_jax.analysis.initial_states import Sampling, norms
from fxt_jax.errors import finite_number, require
from fxt_jax.search.falsify import FalsifyConfig, describe, falsify


@dataclasses.dataclass(frozen=True)
class RegionCertificate:
    """What :func:`region` returns: a certificate-style statement and the search behind it.

    Attributes:
      radius: the largest R with no counterexample found in ||x0|| <= R (0: none certified).
      worst_settling_time: the worst settling time found inside R (None when R = 0).
      worst_x0: where it was found.
      counterexample: the smallest-norm failing case found (a falsifier case dict), or None.
      counterexample_norm: its ||x0||.
      evaluations: trajectory evaluations spent in all searches.
      statement: the result in words.
      searches: every shell searched, with its worst case.
      config: the search's settings.
      integrator: what the searches' exact scores ran on, what was asked and why (every
        search's random phase is the same size, so auto picks the same for each).
    """

    radius: float
    worst_settling_time: float | None
    worst_x0: list | None
    counterexample: dict | None
    counterexample_norm: float | None
    evaluations: int
    statement: str
    searches: list
    config: dict
    integrator: dict | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


MAX_BISECTIONS = 40  # a bracket of 1e12 tolerances: more would run for hours


def check_bracket(r_max, tol, blame: str = "tol") -> tuple[float, float]:
    """(r_max, tol) if both are finite and > 0 and the bisection from r_max down to tol
    takes at most ``MAX_BISECTIONS`` searches; InputError naming the field otherwise (for too
    long a bisection ``blame``: ``"tol"``, or ``"r_max"`` when tol is the one given)."""
    r_max = finite_number("Region.r_max", r_max)
    require(r_max > 0, "Region.r_max", r_max, "must be > 0")
    tol = finite_number("Region.tol", tol)
    require(tol > 0, "Region.tol", tol, "must be > 0")
    require(  # else the bracket [0, r_max] is already narrower: nothing would be bisected
        tol < r_max,
        "Region.tol",
        tol,
        f"must be < r_max = {r_max:g} (the bisection stops once [lo, hi] is narrower)",
    )
    steps = math.ceil(max(0.0, math.log2(r_max) - math.log2(tol)))
    why = f"at most {MAX_BISECTIONS} bisection steps, each a search; this would take {steps}"
    if blame == "r_max":
        require(
            steps <= MAX_BISECTIONS,
            "Region.r_max",
            r_max,
            f"must be in (0, tol * 2^{MAX_BISECTIONS} = {tol * 2**MAX_BISECTIONS:.3g}] at tol = "
            f"{tol:g} ({why})",
        )
    require(
        steps <= MAX_BISECTIONS,
        "Region.tol",
        tol,
        f"must be >= r_max / 2^{MAX_BISECTIONS} = {r_max / 2**MAX_BISECTIONS:.3g} ({why})",
    )
    return r_max, tol


def _failed(record, t1) -> bool:
    return record["score"] >= t1


def region(
    params,
    cfg: FalsifyConfig = FalsifyConfig(budget=400, starts=8),
    *,
    r_max: float = 10.0,
    tol: float = 0.02,
    scenario=None,
    progress=None,
) -> RegionCertificate:
    """The largest radius R with no counterexample found in the ball ||x0|| <= R.

    Args:
      params: the parameter set.
      cfg: the falsifier's settings for each ball (its region is replaced).
      r_max: the largest radius searched.
      tol: bisection stops when the bracket is narrower than this.
      scenario: search the scenario's ranges too.

    Returns:
      :class:`RegionCertificate`.
    """
    r_max, tol = check_bracket(r_max, tol)
    say = progress or (lambda s: None)
    most = 1 + math.ceil(max(0.0, math.log2(r_max) - math.log2(tol)))
    say(
        f"bisection of [0, {r_max:g}] to {tol:g}: at most {most} searches of {cfg.budget} "
        "evaluations each"
    )
    t1 = cfg.options.t1
    evaluations, searches, ran = 0, [], []

    def search(radius, inner=0.0):
        """The falsifier on the shell inner <= ||x0|| <= radius (the inside is already searched)."""
        nonlocal evaluations
        shell = dataclasses.replace(cfg, region=Sampling("ball", radius, inner))
        out = falsify(params, shell, scenario, baseline=False)
        evaluations += out.evaluations
        ran.append(out.integrator)
        searches.append({"radius": radius, "inner": inner, "worst": out.worst})
        w = out.worst
        say(f"  {inner:.4g} <= ||x0|| <= {radius:.4g}: worst {describe(w)}")
        return w

    worst = search(r_max)
    counterexample = worst if _failed(worst, t1) else None
    lo, hi, inside = 0.0, r_max, None
    if counterexample is None:
        lo, inside = r_max, worst
    else:
        hi = float(norms(counterexample["x0"]))
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            found = search(mid, lo)
            if _failed(found, t1):
                counterexample = found
                hi = min(mid, float(norms(found["x0"])))
            else:
                lo = mid
                if inside is None or found["score"] > inside["score"]:
                    inside = found
    if inside is None:  # lo stayed 0: nothing certified
        inside = {"settling_time": None, "x0": None}
    radius = lo
    worst_t = inside["settling_time"]
    statement = (
        f"settles within {worst_t:.3f} s for every ||x0|| <= {radius:.4g}; no counterexample in "
        f"{evaluations} evaluations"
        if worst_t is not None
        else f"no radius certified: a counterexample was found at ||x0|| = {hi:.4g}"
    )
    if counterexample is not None and worst_t is not None:
        statement += f"; the smallest failing state found has ||x0|| = {hi:.4g}"
    return RegionCertificate(
        radius=radius,
        worst_settling_time=worst_t,
        worst_x0=inside["x0"],
        counterexample=counterexample,
        counterexample_norm=hi if counterexample else None,
        evaluations=evaluations,
        statement=statement,
        searches=searches,
        config={
            "r_max": r_max,
            "tol": tol,
            "budget_per_search": cfg.budget,
            "starts": cfg.starts,
            "seed": cfg.seed,
            "options": cfg.options.as_dict(),
        },
        integrator=ran[0],
    )
