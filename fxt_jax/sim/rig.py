"""A rig's realities in the sampled-data loop: measurement quantization, a transport delay of
whole control periods and a first-order actuator lag (docs/rig.md); their knobs' ranges,
validation and draws, then what the loops compute with them.

Both sampled-data loops (``fxt_jax.sim.sampled_data`` on fixed steps,
``fxt_jax.sim.adaptive_sampled`` on error-controlled ones) call these pure functions, so the
two compute the same semantics. Which of the three act is static (the plan's
``delay_slots``, ``quantized``, ``lagged``); their values are traced (``World.delay``,
``World.quantization``, ``World.actuator_lag``). With none acting nothing here is called and
the loops are today's, bit for bit.

* **Quantization**: y_i = q_i round((x_i + nu_i) / q_i) where q_i > 0, y_i = x_i + nu_i where
  q_i = 0. The value is exact; its derivative is the straight-through estimator (identity in
  the measurement, 0 in q), so a gradient through the loop keeps the feedback's sensitivity
  instead of the staircase's zero.
* **Delay**: the control computed from the sample at t_j acts on [t_(j+d), t_(j+d+1)); before
  that, u = 0. The loop carries the commanded controls of the last D periods (D = the
  largest delay the scenario allows, static; d <= D traced), newest first.
* **Actuator lag**: u_a' = (u_h - u_a) / tau, u_a(t0) = 0, with u_h the held (limited,
  delayed) command. u_h is constant over a period, so inside the period starting at t_j
  u_a(t) = u_h + (u_a(t_j) - u_h) exp(-(t - t_j) / tau) exactly: the plant's field reads
  u_a(t) in closed form, and the loop carries u_a at each period's start. No stiffness enters
  the integrator, whatever tau.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.errors import finite_number, require
from fxt_jax.sim.distributions import checked_range, sample

MAX_DELAY = 1000  # control periods: the register of sent controls is this long at most
QUANTUM_RANGE = (1e-12, 1e3)  # a quantization step q_i > 0 lies in here (units of x_i)
LAG_RANGE = (1e-6, 1e3)  # an actuator lag tau > 0 lies in here [s]


def at_rest(spec) -> bool:
    """Whether a rig knob's value is its default: 0 (for every state), which does nothing."""
    entries = spec if isinstance(spec, list) else [spec]
    return all(type(e) in (int, float) and e == 0 for e in entries)


def _check_level(field, spec, entry, bounds, unit) -> None:
    """A quantization step or a lag: 0 (none), a number in ``bounds`` or a uniform /
    log_uniform range inside them."""
    least, most = bounds
    if isinstance(entry, dict):
        require(
            len(entry) == 1 and next(iter(entry)) in ("uniform", "log_uniform"),
            field,
            spec,
            "expected a number or {uniform | log_uniform: [lo, hi]}",
        )
        kind, rng = next(iter(entry.items()))
        lo, hi = checked_range(field, rng, kind)
        require(
            least <= lo and hi <= most,
            field,
            spec,
            f"a range must lie in [{least:g}, {most:g}]{unit} (0, none, is a fixed value only)",
        )
        return
    value = finite_number(field, entry)
    require(
        value == 0 or least <= value <= most,
        field,
        spec,
        f"must be 0 (none) or in [{least:g}, {most:g}]{unit}",
    )


def _whole_periods(field, spec, value) -> int:
    """A delay (or a delay range's end): a whole number of control periods in [0, MAX_DELAY]."""
    value = finite_number(field, value)
    require(
        value.is_integer(),
        field,
        spec,
        "must be a whole number of control periods (the delay counts periods of control_period)",
    )
    require(0 <= value <= MAX_DELAY, field, spec, f"must be in [0, {MAX_DELAY}] control periods")
    return int(value)


def check_knob(n: int, knob, spec, knobs, t1) -> None:
    """A rig knob of a scenario with ``knobs`` for a plant of order ``n`` (docs/rig.md): its
    value in its range (a delay whole, shorter than the horizon ``t1`` where given), then a
    control period, which it needs unless it is 0; InputError naming the knob otherwise."""
    field = f"scenario.{knob}"
    if knob == "quantization":
        entries = spec if isinstance(spec, list) else [spec]
        require(len(entries) in (1, n), field, spec, f"one step or one per state ({n})")
        for entry in entries:
            _check_level(field, spec, entry, QUANTUM_RANGE, " (each state's step)")
    elif knob == "actuator_lag":
        _check_level(field, spec, spec, LAG_RANGE, " s")
    else:
        if isinstance(spec, dict):
            require(
                len(spec) == 1 and next(iter(spec)) == "uniform",
                field,
                spec,
                'a drawn delay is uniform over whole numbers of periods: {"uniform": [lo, hi]}',
            )
            lo, hi = checked_range(field, spec["uniform"], "uniform")
            _whole_periods(field, spec, lo)
            most = _whole_periods(field, spec, hi)
        else:
            most = _whole_periods(field, spec, spec)
        tc = knobs.get("control_period")
        if t1 is not None and type(tc) in (int, float) and tc > 0 and most > 0:
            periods = round(t1 / tc)
            require(
                most < periods,
                field,
                spec,
                f"must be shorter than the horizon: at most {periods - 1} periods of {tc:g} s "
                f"in t1 = {t1:g}",
            )
    require(
        "control_period" in knobs or at_rest(spec),
        field,
        spec,
        "needs sampled-data control: give a control period (control_period, --control-period TC)",
    )


def draws(knobs: dict, n: int, count: int, seed: int) -> tuple[dict, dict]:
    """({rig knob: per-sample values}, {factor name: draws}) of a scenario's ``knobs`` for a
    plant of order ``n``, from ``default_rng([seed, 3])`` in a fixed order (delay,
    quantization by state, actuator_lag): a drawn delay uniform over the whole numbers
    lo..hi, a quantization as (N, n) steps (a single value or range for every state; a drawn
    one named ``quantization``, or ``quantization_i`` per state)."""
    rng = np.random.default_rng([seed, 3])
    values, drawn = {}, {}
    if "delay" in knobs:
        d = knobs["delay"]
        if isinstance(d, dict):
            lo, hi = (int(v) for v in d["uniform"])
            values["delay"] = drawn["delay"] = rng.integers(lo, hi + 1, count)
        else:
            values["delay"] = np.full(count, int(d))
    if "quantization" in knobs:
        q = knobs["quantization"]
        entries = q if isinstance(q, list) else [q]
        columns = [sample(rng, e, 1.0, count) for e in entries]
        for i, (e, column) in enumerate(zip(entries, columns)):
            if isinstance(e, dict):
                drawn["quantization" if len(entries) == 1 else f"quantization_{i + 1}"] = column
        values["quantization"] = np.broadcast_to(np.stack(columns, axis=1), (count, n)).copy()
    if "actuator_lag" in knobs:
        lag = knobs["actuator_lag"]
        values["actuator_lag"] = sample(rng, lag, 1.0, count)
        if isinstance(lag, dict):
            drawn["actuator_lag"] = values["actuator_lag"]
    return values, drawn


class RigState(NamedTuple):
    """What a rig adds to a trajectory's carry (a field is None where its knob does not act).

    Attributes:
      sent: (D,) the commanded controls of periods j-1, ..., j-D (0 before t0).
      u_lag: () the actuator's output u_a at the current period's start.
    """

    sent: jnp.ndarray | None = None
    u_lag: jnp.ndarray | None = None


def structure(scenario) -> dict:
    """The static part of a scenario's rig, as plan fields: the register length, whether the
    samples are quantized, whether the actuator lags."""
    return {
        "delay_slots": scenario.delay_slots,
        "quantized": scenario.quantized,
        "lagged": scenario.lagged,
    }


def check_structure(plan) -> None:
    """A fixed-step plan's rig needs sampled-data control (InputError naming the field)."""
    require(plan.delay_slots >= 0, "Plan.delay_slots", plan.delay_slots, "must be >= 0")
    require(
        plan.substeps or not (plan.delay_slots or plan.quantized or plan.lagged),
        "Plan.substeps",
        plan.substeps,
        "a delay, quantization or actuator lag needs sampled-data control (substeps >= 1)",
    )


def check_world(plan, world) -> None:
    """Refuse a World that lacks a value the plan's rig reads (InputError naming it)."""
    for needed, name in ((plan.quantized, "quantization"), (plan.lagged, "actuator_lag")):
        require(
            not needed or getattr(world, name) is not None,
            f"World.{name}",
            None,
            f"the scenario has {name}: give its World (fxt_jax.sim.scenario.fixed, or worlds "
            "of a draw)",
        )


def initial(plan, dtype) -> RigState | None:
    """The rig's state at t0: nothing sent before t0 (u = 0), u_a(t0) = 0; None when neither
    a delay nor a lag acts (nothing is carried)."""
    if not (plan.delay_slots or plan.lagged):
        return None
    zero = jnp.zeros((), dtype)
    return RigState(
        jnp.zeros((plan.delay_slots,), dtype) if plan.delay_slots else None,
        zero if plan.lagged else None,
    )


@jax.custom_jvp
def quantized(v, q):
    """q round(v / q) where q > 0, v where q = 0 (leafwise over the components).

    Double ``where``: v / q is only formed with q > 0. The derivative is the straight-through
    estimator (module docstring)."""
    on = q > 0
    step = jnp.where(on, q, 1.0)
    return jnp.where(on, step * jnp.round(v / step), v)


@quantized.defjvp
def _quantized_jvp(primals, tangents):
    v, q = primals
    dv, _ = tangents
    return quantized(v, q), dv


def measurement(plan, seen, world):
    """The sample the controller gets: ``seen`` (the state plus its noise draw) quantized by
    ``world.quantization`` where the plan quantizes."""
    if not plan.quantized:
        return seen
    return seen._replace(x=quantized(seen.x, world.quantization.astype(seen.x.dtype)))


def delayed(plan, rig: RigState | None, u_now, world):
    """(the commanded control acting in this period, the register for the next period):
    with delay d the one sent d periods ago (``u_now`` itself for d = 0), from the register
    ``rig.sent`` and ``u_now`` pushed in front of it; ``u_now`` and the register unchanged
    without a delay."""
    if not plan.delay_slots:
        return u_now, None
    full = jnp.concatenate([jnp.reshape(u_now, (1,)), rig.sent])
    d = plan.delay_slots if world.delay is None else world.delay
    return full[d], full[: plan.delay_slots]


def plant_input(plan, u_held, u_start, tau, since):
    """The control the plant sees ``since`` seconds into a period: ``u_held``, or through the
    lag :func:`lag_output` where the plan lags."""
    if not plan.lagged:
        return u_held
    return lag_output(u_held, u_start, tau, since)


def lag_output(u_held, u_start, tau, since):
    """The lag's output ``since`` seconds into a period that started at ``u_start`` with
    ``u_held`` held: the closed form u_h + (u_a(t_j) - u_h) exp(-since / tau) (module
    docstring); tau = 0 is no lag (double ``where``: since / tau is only formed with tau > 0)."""
    on = tau > 0
    decay = jnp.exp(-since / jnp.where(on, tau, 1.0))
    return jnp.where(on, u_held + (u_start - u_held) * decay, u_held)


def advanced(plan, rig: RigState | None, sent, u_held, tau, span) -> RigState | None:
    """The rig's state at the next period's start, ``span`` seconds on: the new register
    ``sent`` and u_a at the period's end."""
    if rig is None:
        return None
    u_lag = plant_input(plan, u_held, rig.u_lag, tau, span) if plan.lagged else None
    return RigState(sent, u_lag)
