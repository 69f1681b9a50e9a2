"""The integrator ``auto`` chooses: error-controlled steps wherever they apply, RK4 elsewhere.

``SimOptions(integrator="auto")`` is every command's and library call's default. One rule,
:func:`choose`, turns it into a concrete integrator for a run, with the reason, so that what
ran can be printed and stored beside every result (docs/numerics.md, "Which integrator runs"):

* ``adaptive`` (``fxt_jax.sim.adaptive``): continuous control, with or without an actuator
  limit, and sampled-data control in a batch (``fxt_jax.sim.adaptive_sampled``);
* ``rk4`` at ``dt`` where error-controlled steps do not apply: a gradient (the tuner's and the
  falsifier's ascent, or any ``jax.grad``/``jvp`` of a rollout: reverse mode does not pass
  through the step-size controller's loop), a stored or single sampled-data trajectory,
  noise without a control period (it samples every dt: no stretch to stride), a control period
  no longer than the step floor, a tolerance below the dtype's resolution (float32 at the
  default 1e-7), a horizon with more control periods than the step budget, and a batch too
  small to repay the adaptive solver's compilation (:data:`SMALL_BATCH_STEPS`).

A run that exhausts the step budget on ``auto`` is finished on RK4 (``run_batch``: just the
samples that ran out; ``rollout``: the trajectory), and says so; under ``jit`` or ``vmap``,
where that cannot be seen, such a trajectory reads "not settled" (``summarized``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from fxt_jax.sim.options import ADAPTIVE, AUTO, SimOptions

FALLBACK = "rk4"  # what ``auto`` runs where error-controlled steps do not apply
# A batch of fewer RK4 step-samples (trajectories x t1 / dt) than this runs on RK4: on 2 CPU
# cores the adaptive batch takes about 8 s longer to compile and saves about 7.5 us per
# step-sample (paper-case1-damped, 16 states x 10 s: 23.1 s of processor time cold, 0.3 s
# warm, against RK4's 16.3 s and 1.5 s), so it pays from about 10^6 (100 states x 10 s)
SMALL_BATCH_STEPS = 1_000_000


class Choice(NamedTuple):
    """The integrator a run uses.

    Attributes:
      options: the options with a concrete integrator (never ``auto``).
      requested: the integrator asked for (``auto`` by default).
      reason: why this one runs (one clause).
    """

    options: SimOptions
    requested: str
    reason: str

    @property
    def integrator(self) -> str:
        return self.options.integrator

    def describe(self) -> str:
        """One line for a command's output: ``integrator: adaptive (dopri5, rtol 1e-07, ...)``."""
        o = self.options
        if o.integrator == ADAPTIVE:
            what = (
                f"adaptive ({o.pair}, rtol {o.rtol:g}, atol {o.atol:g}, step floor {o.h_min:g} s)"
            )
        else:
            what = f"{o.integrator} at dt = {o.dt:g} s"
        asked = f"{self.requested}: " if self.requested == AUTO else ""
        return f"integrator: {what} ({asked}{self.reason})"

    def record(self) -> dict:
        """JSON-ready: the integrator that ran, what was asked, and why."""
        return {"integrator": self.integrator, "requested": self.requested, "reason": self.reason}


def traced(tree) -> bool:
    """Whether any leaf of ``tree`` is being traced (``jit``, ``vmap``, ``grad``)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(tree))


def differentiated(tree) -> bool:
    """Whether any leaf of ``tree`` is being differentiated (``grad``, ``jvp``, ``jacfwd``,
    also through ``jit`` or ``vmap``): a tracer of JAX's autodiff, possibly under a batching
    tracer."""

    def autodiff(x) -> bool:
        while isinstance(x, jax.core.Tracer):
            if type(x).__module__.endswith("interpreters.ad"):
                return True
            x = getattr(x, "val", getattr(x, "primal", None))
        return False

    return any(autodiff(leaf) for leaf in jax.tree_util.tree_leaves(tree))


def choose(
    options: SimOptions,
    scenario=None,
    *,
    batch: bool = False,
    save: bool = False,
    gradient: bool = False,
    samples: int | None = None,
) -> Choice:
    """The :class:`Choice` for ``options`` under ``scenario`` (module docstring's rule).

    Args:
      batch: the run is a batch (``run_batch``), where sampled-data control takes adaptive
        steps; a single rollout's does not.
      save: a stored trajectory is asked for.
      gradient: the run is differentiated (smooth surrogates or checkpointing asked for, or
        the parameters are autodiff tracers, :func:`differentiated`).
      samples: the batch's size where it is known: below :data:`SMALL_BATCH_STEPS` step-samples
        RK4 finishes sooner (None: not counted, as for validating a plan).
    """
    if options.integrator != AUTO:
        return Choice(options, options.integrator, "as asked")

    def fixed(reason: str) -> Choice:
        return Choice(options.replace(integrator=FALLBACK), AUTO, reason)

    if gradient:
        return fixed("gradients run on fixed steps")
    floor = 50 * float(jnp.finfo(options.resolved_dtype).eps)
    if options.rtol < floor:
        return fixed(f"rtol {options.rtol:g} is below {options.resolved_dtype}'s resolution")
    if batch and samples is not None and samples * options.n_steps < SMALL_BATCH_STEPS:
        return fixed(
            f"{samples} x {options.n_steps} steps: a batch this small finishes on RK4 before "
            f"adaptive steps would compile (they pay from {SMALL_BATCH_STEPS:.0e} step-samples)"
        )
    substeps = 0 if scenario is None else scenario.substeps(options.dt)
    if substeps:
        tc = substeps * options.dt
        if "control_period" not in scenario.knobs:
            return fixed("noise without a control period samples every dt")
        if save or not batch:
            return fixed("a single sampled-data trajectory runs on fixed steps")
        if tc <= options.h_min:
            return fixed(f"the control period {tc:g} s is no longer than the step floor")
        if options.max_steps <= options.n_steps // substeps:
            return fixed("more control periods than the step budget")
        return Choice(options.replace(integrator=ADAPTIVE), AUTO, "sampled-data control")
    return Choice(options.replace(integrator=ADAPTIVE), AUTO, "error-controlled steps apply")
