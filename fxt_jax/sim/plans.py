"""The static structure of a run: :class:`Plan` (fixed steps), or an adaptive plan
(``fxt_jax.sim.adaptive.AdaptivePlan``, ``fxt_jax.sim.adaptive_sampled.SampledPlan``), from
the options and the scenario's structure (:func:`plan_for`)."""

from __future__ import annotations

import dataclasses

from fxt_jax.errors import choice, require
from fxt_jax.sim import adaptive, adaptive_sampled, rig
from fxt_jax.sim.choice import choose
from fxt_jax.sim.integrators import INTEGRATORS
from fxt_jax.sim.options import ADAPTIVE, AUTO, SimOptions
from fxt_jax.sim.scenario import ScenarioSpec

CHECKPOINTS = ("none", "step", "nested")


@dataclasses.dataclass(frozen=True)
class Plan:
    """The static structure of a scan (a hashable jit argument; numbers live in :class:`Clock`).

    Attributes:
      integrator: key of ``fxt_jax.sim.integrators.INTEGRATORS``.
      dtype: ``"float64"`` or ``"float32"``.
      save: store every sample (``Trajectory``) or only the in-scan metrics.
      checkpoint: rematerialisation for reverse mode: ``"none"`` stores every step's
        intermediates, ``"step"`` one carry per step, ``"nested"`` about 2 sqrt(N) carries.
      limited: the actuator saturates at ``World.u_max`` (docs/scenarios.md).
      anti_windup: with a limit, scale the adaptive laws' driving terms while saturated.
      substeps: plant steps of dt per control period (sampled-data control,
        ``fxt_jax.sim.sampled_data``); 0 is continuous control, the paper's loop.
      delay_slots: the length D of the register of sent controls (the largest delay, in
        periods, ``World.delay`` may take; 0: no delay), ``fxt_jax.sim.rig``.
      quantized: the samples are quantized by ``World.quantization``.
      lagged: the actuator lags with time constant ``World.actuator_lag``.
      looped: the integrator's stages in a loop (``fxt_jax.sim.integrators.rk4_looped``):
        the same numbers from a program that compiles 1.7-2.4 times faster and runs a wide
        vmapped batch about 1.4 times slower (docs/numerics.md, "Compiled size"). One
        rollout (``rollout``, ``simulate``, what the tuner and the falsifier differentiate)
        is looped; a batch (``run_batch``) is looped when it is small enough to be over
        sooner so (``fxt_jax.analysis.batch.LOOPED_STEP_SAMPLES``).
    """

    integrator: str = "rk4"
    dtype: str = "float64"
    save: bool = False
    checkpoint: str = "none"
    limited: bool = False
    anti_windup: bool = True
    substeps: int = 0
    delay_slots: int = 0
    quantized: bool = False
    lagged: bool = False
    looped: bool = False

    def __post_init__(self):
        choice("Plan.integrator", self.integrator, INTEGRATORS)
        choice("Plan.checkpoint", self.checkpoint, CHECKPOINTS)
        require(self.substeps >= 0, "Plan.substeps", self.substeps, "must be >= 0")
        rig.check_structure(self)


def plan_for(options: SimOptions, scenario: ScenarioSpec | None = None, **kw) -> Plan:
    """The Plan of ``options`` under ``scenario``'s structure (limit, anti-windup, period,
    rig). ``integrator="auto"`` is resolved as for a batch (:func:`fxt_jax.sim.choice.choose`);
    a single rollout resolves it first, in :func:`fxt_jax.sim.engine.rollout`."""
    if options.integrator == AUTO:
        gradient = kw.get("checkpoint", "none") != "none"
        options = choose(
            options, scenario, batch=True, save=kw.get("save", False), gradient=gradient
        ).options
    if options.integrator == ADAPTIVE:
        require(
            kw.get("checkpoint", "none") == "none",
            "SimOptions.integrator",
            ADAPTIVE,
            "gradients (tuning, falsification) run on fixed steps; use rk4 (or auto)",
        )
        substeps = 0 if scenario is None else scenario.substeps(options.dt)
        if substeps:  # sampled-data control: every control instant a step boundary
            return _sampled_plan(options, scenario, substeps, kw.get("save", False))
        limited = scenario is not None and scenario.limited
        anti_windup = scenario is None or scenario.anti_windup
        return adaptive.plan_for(
            options, save=kw.get("save", False), limited=limited, anti_windup=anti_windup
        )
    if scenario is None:
        return Plan(options.integrator, options.resolved_dtype, **kw)
    substeps = scenario.substeps(options.dt)
    require(
        not substeps or options.n_steps % substeps == 0,
        "SimOptions.t1",
        options.t1,
        f"must be a whole number of control periods ({substeps} steps of dt each)",
    )
    return Plan(
        options.integrator,
        options.resolved_dtype,
        limited=scenario.limited,
        anti_windup=scenario.anti_windup,
        substeps=substeps,
        **rig.structure(scenario),
        **kw,
    )


def _sampled_plan(options, scenario, substeps, save):
    """The :class:`~fxt_jax.sim.adaptive_sampled.SampledPlan` of an explicit ``adaptive``
    under sampled-data control, refused (naming the field) where it does not apply."""
    tc, periods = substeps * options.dt, options.n_steps // substeps
    rule = lambda ok, why: require(ok, "SimOptions.integrator", ADAPTIVE, why)  # noqa: E731
    rule(
        "control_period" in scenario.knobs,
        "noise without a control period samples every dt: give a control period, or use rk4 "
        "(or auto)",
    )
    rule(
        tc > options.h_min,
        f"a control period of {tc:g} s is no longer than the step floor h_min "
        f"({options.h_min:g} s): every step would sit at the floor; use rk4 (or auto)",
    )
    require(
        options.n_steps % substeps == 0,
        "SimOptions.t1",
        options.t1,
        f"must be a whole number of control periods ({tc:g} s)",
    )
    require(
        options.max_steps > periods,
        "SimOptions.max_steps",
        options.max_steps,
        f"must exceed the {periods} control periods of the horizon (a step per period at least)",
    )
    rule(
        not save,
        "a stored sampled-data trajectory runs on fixed steps; use rk4 or auto (batches, as "
        "fxt montecarlo and compare run them, take adaptive steps)",
    )
    return adaptive_sampled.SampledPlan(
        options.pair,
        options.resolved_dtype,
        max_steps=options.max_steps,
        period=tc,
        limited=scenario.limited,
        anti_windup=scenario.anti_windup,
        **rig.structure(scenario),
    )
