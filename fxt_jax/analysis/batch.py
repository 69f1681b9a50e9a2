"""The sharded batch driver: many initial states through the rollout engine, in chunks.

The sample axis is vmapped and sharded over ``jax.devices()`` with a ``NamedSharding``; the
horizon runs in time segments, and between segments diverged samples are dropped and the
survivors repacked into full chunks of one shape (one compilation per shape).
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from fxt_jax.analysis.processes import across_processes
from fxt_jax.errors import InputError, require, whole_number
from fxt_jax.params.paramset import cast_params, for_sample
from fxt_jax.sim.adaptive import clock as adaptive_clock
from fxt_jax.sim.adaptive_sampled import SampledPlan
from fxt_jax.sim.choice import FALLBACK, choose
from fxt_jax.sim.engine import Plan, engine, plan_for
from fxt_jax.sim.metrics import Summary
from fxt_jax.sim.options import ADAPTIVE, ANALYSIS_OPTIONS, AUTO, Clock, SimOptions, clock
from fxt_jax.sim.resources import check_batch
from fxt_jax.sim.scenario import nominal_world


class BatchResult(NamedTuple):
    """What :func:`run_batch` returns.

    Attributes:
      summary: per-sample metrics, a :class:`fxt_jax.sim.metrics.Summary` of numpy arrays
        with a leading axis of N samples (status, settling_time, effort, peak_u, final_abs,
        tail_max, t_fail, runaway, saturation_fraction, chattering).
      n_steps: steps of dt in the horizon.
      steps_simulated: sample-steps actually run (padding and diverged samples excluded).
      seconds: wall time of the run.
      devices: the devices the sample axis was sharded over.
      steps: with ``integrator="adaptive"``, per-sample ``{"accepted": (N,), "rejected":
        (N,)}`` step counts (``steps_simulated`` is then their total); else None.
      integrator: what ran (``fxt_jax.sim.choice.Choice.record``, and ``"fixed_step_samples"``:
        the samples ``auto`` finished on RK4 because their step budget ran out).
    """

    summary: Summary
    n_steps: int
    steps_simulated: int
    seconds: float
    devices: tuple
    steps: dict | None = None
    integrator: dict | None = None

    def to_dict(self) -> dict:
        """JSON-ready run information and per-sample arrays (as lists)."""
        return {
            **{k: np.asarray(v).tolist() for k, v in self.summary._asdict().items()},
            **{f"{k}_steps": np.asarray(v).tolist() for k, v in (self.steps or {}).items()},
            "n_steps": self.n_steps,
            "steps_simulated": self.steps_simulated,
            "seconds": self.seconds,
            "devices": list(self.devices),
            "integrator": self.integrator,
        }


ADAPTIVE_SEGMENT = 48  # attempted steps per segment with integrator="adaptive"
SAMPLED_SEGMENT = 256  # the same under sampled-data control (about a step per period)
# on CPU an adaptive batch runs in one chunk size from start to end: one compilation, not a
# second for the stragglers (docs/numerics.md; accelerators keep the two shapes). A batch of
# at most ONE_SHAPE_CALLS straggler-sized chunks runs in them; a larger one in chunks of
# chunk / CPU_ADAPTIVE_DIVISOR lanes (measured on the 10^5-state box-3 command: 1024 lanes
# 25.1 s end to end, 4096 then 256 for the stragglers 28.5 s, 2048 27.0 s, 512 28.0 s)
ONE_SHAPE_CALLS = 32
CPU_ADAPTIVE_DIVISOR = 4
# a fixed-step batch of at most this many step-samples per device (trajectories x t1 / dt)
# runs RK4's stages in a loop (``Plan.looped``, the same numbers): on one CPU core its program
# compiles about 1.4 s sooner and runs 0.1-0.24 s longer per 10^6 step-samples, so below
# 6e6-1.3e7 the batch is over sooner (docs/numerics.md, "Compiled size")
LOOPED_STEP_SAMPLES = 4_000_000


def _sample_params(params, x0, values, value_keys, dtype):
    """The parameter set of one sample: its x0 and its own plant-constant values."""
    constants = {key: values[j] for j, key in enumerate(value_keys)}
    return cast_params(for_sample(params, x0, constants), dtype)


@functools.partial(jax.jit, static_argnames=("plan", "value_keys"))
def _batch_start(params, x0s, values, worlds, *, plan: Plan, value_keys):
    eng, dtype = engine(plan), jnp.dtype(plan.dtype)
    return jax.vmap(lambda x0, v: eng.start(_sample_params(params, x0, v, value_keys, dtype)))(
        x0s, values
    )


@functools.partial(jax.jit, static_argnames=("plan", "n_steps", "value_keys"))
def _batch_advance(
    params, x0s, values, worlds, carry, k0, clk: Clock, *, plan: Plan, n_steps, value_keys
):
    """One time segment of the scan for a chunk of samples (vmapped); metrics only."""
    eng, dtype = engine(plan), jnp.dtype(plan.dtype)

    def one(x0, v, w, c):
        p = _sample_params(params, x0, v, value_keys, dtype)
        return eng.advance(p, c, k0, clk, n_steps=n_steps, world=w)[0]

    return jax.vmap(one)(x0s, values, worlds, carry)


@functools.partial(jax.jit, static_argnames=("plan", "n_steps", "value_keys"))
def _batch_finish(
    params, x0s, values, worlds, carry, clk: Clock, *, plan: Plan, n_steps, value_keys
):
    eng, dtype = engine(plan), jnp.dtype(plan.dtype)

    def one(x0, v, w, c):
        p = _sample_params(params, x0, v, value_keys, dtype)
        return eng.finish(p, c, clk, n_steps=n_steps, world=w).summary

    return jax.vmap(one)(x0s, values, worlds, carry)


def balanced_chunk(count: int, chunk: int, n_devices: int) -> int:
    """The chunk size actually used: as even as possible across ceil(count / chunk) calls
    (so the last chunk is not mostly padding), rounded up to a multiple of the devices."""
    calls = -(-count // max(1, chunk))
    per_call = -(-count // calls)
    return -(-per_call // n_devices) * n_devices


def straggler_chunk(alive: int, chunk: int, n_devices: int) -> int:
    """The chunk of an adaptive segment: ``chunk``, or chunk / 16 (at least 8 per device)
    once that few samples are still running, so that the last, slowest samples do not step
    a full chunk of padding (one more compilation when it is used)."""
    size = -(-max(chunk // 16, 8 * n_devices) // n_devices) * n_devices
    return size if alive <= size < chunk else chunk


def segments(n_steps: int, segment: int) -> list:
    """(first step, length) of consecutive time segments of at most ``segment`` steps."""
    segment = max(1, min(segment, n_steps))
    return [(k0, min(segment, n_steps - k0)) for k0 in range(0, n_steps, segment)]


def _scatter(dst, part, src) -> None:
    """Write the first ``part.size`` rows of each leaf of ``src`` into rows ``part`` of ``dst``."""
    jax.tree_util.tree_map(lambda d, s_: d.__setitem__(part, np.asarray(s_)[: part.size]), dst, src)


def _padded(index, size):
    """``index`` padded to ``size`` entries by repeating its first entry (results discarded)."""
    return np.concatenate([index, np.full(size - index.size, index[0], index.dtype)])


def _value_table(params, plant_values, count):
    """(keys, (N, K) table) of per-sample plant-constant values."""
    keys = tuple(sorted(plant_values or {}))
    table = np.ones((count, len(keys)))
    for j, key in enumerate(keys):
        if key not in params.plant_constants:
            raise InputError(
                "plant_values",
                key,
                f"unknown constant; the plant has {', '.join(sorted(params.plant_constants))}",
            )
        column = np.asarray(plant_values[key], np.float64).reshape(-1)
        require(
            column.size == count,
            f"plant_values.{key}",
            f"{column.size} values",
            f"one per sample ({count})",
        )
        require(
            bool(np.all(np.isfinite(column))),
            f"plant_values.{key}",
            "non-finite",
            "values must be finite",
        )
        table[:, j] = column
    return keys, table


def run_batch(
    params,
    x0s,
    options: SimOptions = ANALYSIS_OPTIONS,
    *,
    chunk: int = 4096,
    segment: int = 250,
    devices=None,
    plant_values: dict | None = None,
    scenario=None,
    worlds=None,
    progress=None,
) -> BatchResult:
    """Per-sample metrics for every initial state in ``x0s`` (N, n), as numpy arrays.

    The horizon is run in time segments of ``segment`` steps. Between segments, samples that
    have diverged are dropped and the survivors are packed into full chunks, so a diverged
    sample stops costing work at the end of the segment in which it failed. Each sample's
    statuses, settling and divergence times are those of one uninterrupted scan (the carry
    passes through unchanged), whatever the chunk, segment or device count; other floats agree
    to rounding (~1e-13: a repacked sample may sit in another SIMD lane). With
    ``integrator="adaptive"`` a segment is that many attempted steps of every sample, samples
    that reached t1 are dropped too, and such a rounding difference can move an accept or
    reject decision, so a sample agrees with itself run elsewhere to the tolerance.

    Args:
      params: the ParamSet (its x0 is replaced by each sample).
      x0s: initial states, shape (N, n).
      options: :class:`SimOptions` (horizon, step, band, integrator, dtype, blow-up bound).
      chunk: at most this many samples per compiled call (balanced across calls and rounded
        up to a multiple of the device count, see :func:`balanced_chunk`); the last chunk
        is padded, so every call has one shape and compiles once (twice when ``segment``
        does not divide the number of steps: the last segment is shorter).
      segment: steps per time segment (compaction interval; adaptive segments are
        ``ADAPTIVE_SEGMENT`` attempted steps).
      devices: the devices to shard the sample axis over (default ``jax.devices()``).
      plant_values: optional {constant name: (N,) values}, each sample's own plant and
        disturbance constants (a scenario draw, ``fxt_jax.sim.scenario.draw``).
      scenario: the structure of the world (limit, anti-windup, control period) and
        ``worlds`` its per-sample traced values (``fxt_jax.sim.scenario.worlds``, leading axis N).
      progress: callable receiving a line every few time segments (about ten in all).

    Returns:
      :class:`BatchResult`.
    """
    x0s = np.asarray(x0s, np.float64)
    require(
        x0s.ndim == 2 and x0s.shape[0] >= 1,
        "x0s",
        f"shape {x0s.shape}",
        "expected (N, n) with N >= 1",
    )
    count, n = x0s.shape
    require(n == params.n, "x0s", f"{n} components", f"the plant has n = {params.n}")
    require(bool(np.all(np.isfinite(x0s))), "x0s", "non-finite", "initial states must be finite")
    whole_number("chunk", chunk, 1)
    whole_number("segment", segment, 1)
    chosen = choose(options, scenario, batch=True, samples=count)
    options = chosen.options
    register = getattr(scenario, "delay_slots", 0)
    check_batch(count, n, options.n_steps, progress, register, options.integrator == ADAPTIVE)
    if devices is None and jax.process_count() > 1:
        _value_table(params, plant_values, count)  # validate before slicing

        def local_run(x0s, plant_values, worlds, progress):
            return run_batch(
                params, x0s, options, chunk=chunk, segment=segment, devices=jax.local_devices(),
                plant_values=plant_values, scenario=scenario, worlds=worlds, progress=progress,
            )  # fmt: skip

        fields = across_processes(local_run, x0s, plant_values, worlds, progress)
        return BatchResult(**fields, integrator=chosen.record())
    devices = list(devices or jax.devices())
    dtype = jnp.dtype(options.resolved_dtype)
    looped = count * options.n_steps <= LOOPED_STEP_SAMPLES * len(devices)
    plan = plan_for(options, scenario, looped=looped)  # (adaptive plans have their own stages)
    if plan.substeps:  # segments of whole control periods
        segment = max(plan.substeps, segment // plan.substeps * plan.substeps)
    n_steps = options.n_steps
    adaptive = options.integrator == ADAPTIVE
    clk = adaptive_clock(options) if adaptive else clock(options)
    chunk = balanced_chunk(count, chunk, len(devices))
    sampled = isinstance(plan, SampledPlan)  # a step per period, all done together: no stragglers
    one_shape = adaptive and not sampled and devices[0].platform == "cpu"
    if one_shape:  # on CPU one chunk size from start to end: one compilation
        small = straggler_chunk(0, chunk, len(devices))
        wide = small if -(-count // small) <= ONE_SHAPE_CALLS else chunk // CPU_ADAPTIVE_DIVISOR
        chunk = balanced_chunk(count, max(wide, 1), len(devices))
    keys, values = _value_table(params, plant_values, count)
    if worlds is None:
        one = nominal_world(n, dtype)
        worlds = jax.tree_util.tree_map(
            lambda a: np.broadcast_to(np.asarray(a), (count,) + a.shape), one
        )
    worlds = jax.tree_util.tree_map(np.asarray, worlds)
    mesh = Mesh(np.asarray(devices), ("batch",))
    sample_sharding = NamedSharding(mesh, PartitionSpec("batch"))
    params_dev = jax.device_put(params, NamedSharding(mesh, PartitionSpec()))
    x0s_d, values_d = x0s.astype(dtype), values.astype(dtype)
    put = functools.partial(jax.device_put, device=sample_sharding)
    static = dict(plan=plan, value_keys=keys)

    def chunks(index, size=chunk):
        for lo in range(0, index.size, size):
            part = index[lo : lo + size]
            yield part, _padded(part, size)

    def gathered(tree, idx):
        return jax.tree_util.tree_map(lambda a: put(a[idx]), tree)

    def inputs(idx):
        """The per-sample inputs of the chunk ``idx``, placed on the devices."""
        return params_dev, put(x0s_d[idx]), put(values_d[idx]), gathered(worlds, idx)

    start_time = time.perf_counter()
    everyone = np.arange(count)
    carry = None
    for part, idx in chunks(everyone):
        out = _batch_start(*inputs(idx), **static)
        if carry is None:
            carry = jax.tree_util.tree_map(lambda a: np.zeros((count,) + a.shape[1:], a.dtype), out)
        _scatter(carry, part, out)
    simulated = 0
    plan_segments = segments(n_steps, segment)
    if adaptive:  # segments of attempted steps until every sample is done
        length = SAMPLED_SEGMENT if sampled else ADAPTIVE_SEGMENT
        plan_segments = [(0, length)] * -(-options.max_steps // length)
    report_every = -(-len(plan_segments) // 10)  # at most about ten progress lines
    for j, (k0, length) in enumerate(plan_segments):
        alive = np.flatnonzero(~carry.done if adaptive else carry.acc.alive)
        if alive.size == 0:
            break
        if adaptive and progress and j % 10 == 0:
            progress(f"  {j * length} attempted steps: {alive.size} of {count} samples running")
        size = straggler_chunk(alive.size, chunk, len(devices)) if adaptive else chunk
        size = chunk if one_shape else size  # (one compiled shape, chosen above)
        for part, idx in chunks(alive, size):
            out = _batch_advance(
                *inputs(idx), gathered(carry, idx), k0, clk, n_steps=length, **static
            )
            _scatter(carry, part, out)
        simulated += alive.size * length
        due = (j + 1) % report_every == 0 or j + 1 == len(plan_segments)
        if not adaptive and progress and due:
            elapsed = time.perf_counter() - start_time
            progress(
                f"  t = {(k0 + length) * options.dt:g}/{options.t1:g} s: "
                f"{int(carry.acc.alive.sum())} of {count} samples alive, {elapsed:.1f} s, "
                f"{simulated / elapsed:.3g} trajectory-steps/s simulated"
            )
    parts = []
    for part, idx in chunks(everyone):
        # the adaptive finish reads t1 from its clock: no static step count to recompile on
        last = 0 if adaptive else n_steps
        out = _batch_finish(*inputs(idx), gathered(carry, idx), clk, n_steps=last, **static)
        parts.append(jax.tree_util.tree_map(lambda a, m=part.size: np.asarray(a)[:m], out))
    joined = Summary(*(np.concatenate([getattr(p, f) for p in parts]) for f in Summary._fields))
    steps = None
    record = chosen.record()
    if adaptive:
        stuck = np.flatnonzero(~carry.done)
        require(
            stuck.size == 0 or chosen.requested == AUTO,
            "SimOptions.max_steps",
            options.max_steps,
            f"{stuck.size} of {count} samples did not reach t1 within this many attempted "
            "steps; raise it, loosen rtol/atol, or let the integrator be auto (it finishes "
            "such samples on fixed steps)",
        )
        steps = {"accepted": carry.acc.accepted.copy(), "rejected": carry.acc.rejected.copy()}
        simulated = int(steps["accepted"].sum() + steps["rejected"].sum())
        if stuck.size:  # auto: the samples whose budget ran out, on fixed steps
            if progress:
                progress(f"  {stuck.size} samples ran out of adaptive steps: finished on rk4")
            again = run_batch(
                params,
                x0s[stuck],
                options.replace(integrator=FALLBACK),
                chunk=chunk,
                devices=devices,
                plant_values={k: np.asarray(v)[stuck] for k, v in (plant_values or {}).items()},
                scenario=scenario,
                worlds=jax.tree_util.tree_map(lambda a: np.asarray(a)[stuck], worlds),
            )
            for field in Summary._fields:
                getattr(joined, field)[stuck] = getattr(again.summary, field)
            simulated += again.steps_simulated
        record["fixed_step_samples"] = int(stuck.size)
    return BatchResult(
        summary=joined,
        n_steps=n_steps,
        steps_simulated=simulated,
        seconds=time.perf_counter() - start_time,
        devices=tuple(str(d) for d in devices),
        steps=steps,
        integrator=record,
    )
