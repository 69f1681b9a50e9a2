"""Monte-Carlo over initial states: is the settling time bounded independently of x0?

The paper's claim (Theorem 1, Remark 3) is that the settling time does not depend on the
initial state. This module samples initial states, runs the closed loop for each one
(vmapped, metrics accumulated inside the scan, no trajectory stored), sharded over
``jax.devices()``, and reports statuses, statistics over the settled samples, and a verdict
on settling time against ||x0||.

Samples are drawn on the host from ``numpy.random.default_rng(seed)`` before any chunking,
so the same seed gives the same samples, and per-sample results do not depend on the chunk
size or the number of devices.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from fxt_jax.closed_loop import cast_params, component_names
from fxt_jax.metrics import DIVERGED, NOT_SETTLED, SETTLED, STATUS_NAMES
from fxt_jax.simulation import DEFAULT_BLOWUP, advance, default_dtype, finish, n_steps_for, start

# --- sampling --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Sampling:
    """How initial states are drawn.

    kind: ``box`` (uniform in [-r1, r1]^n), ``ball`` (uniform in the shell r0 <= ||x|| <= r1;
    r0 = 0 is the ball), ``grid`` (``per_axis`` points per axis on [-r1, r1]^n) or ``file``.
    """

    kind: str = "box"
    r1: float = 1.0
    r0: float = 0.0
    per_axis: int = 0
    path: str = ""


def sample_initial_states(sampling: Sampling, n: int, count: int, seed: int) -> np.ndarray:
    """Initial states, shape (N, n) float64, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    if sampling.kind == "box":
        return rng.uniform(-sampling.r1, sampling.r1, size=(count, n))
    if sampling.kind == "ball":
        direction = rng.standard_normal((count, n))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        # radius with density proportional to r^(n-1) between r0 and r1 (uniform in volume)
        u = rng.uniform(size=(count, 1))
        radius = (sampling.r0**n + u * (sampling.r1**n - sampling.r0**n)) ** (1.0 / n)
        return direction * radius
    if sampling.kind == "grid":
        axis = np.linspace(-sampling.r1, sampling.r1, sampling.per_axis)
        mesh = np.meshgrid(*([axis] * n), indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=1)
    if sampling.kind == "file":
        return load_x0_file(sampling.path, n)
    raise ValueError(f"sampling kind {sampling.kind!r}: choose box, ball, grid or file")


def load_x0_file(path: str, n: int) -> np.ndarray:
    """Initial states from a CSV (comma-separated, '#' comments) or .npy file, one per row."""
    try:
        data = np.load(path) if str(path).endswith(".npy") else np.loadtxt(path, delimiter=",", ndmin=2)
    except OSError as exc:
        raise ValueError(f"--x0-file {path}: cannot read ({exc})") from None
    except ValueError as exc:
        raise ValueError(f"--x0-file {path}: not a table of numbers ({exc})") from None
    data = np.asarray(data, dtype=np.float64)
    if data.ndim == 1:
        data = data[None, :]
    if data.ndim != 2 or data.shape[1] != n or data.shape[0] == 0:
        raise ValueError(f"--x0-file {path}: expected rows of {n} values (one initial state each), got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"--x0-file {path}: contains non-finite values")
    return data


# --- the batched run -------------------------------------------------------------------------


def _mesh(devices):
    return Mesh(np.asarray(devices), ("batch",))


def _sample_params(params, x0, factor, factor_keys, dtype):
    """The parameter set of one sample: its x0 and its plant constants scaled by ``factor``."""
    constants = dict(params.plant_constants)
    for j, key in enumerate(factor_keys):
        constants[key] = constants[key] * factor[j]
    return cast_params(params.replace(x0=x0, plant_constants=constants), dtype)


@functools.partial(jax.jit, static_argnames=("dtype", "factor_keys"))
def _batch_start(params, x0s, factors, *, dtype, factor_keys):
    return jax.vmap(lambda x0, fac: start(_sample_params(params, x0, fac, factor_keys, dtype), dtype))(x0s, factors)


@functools.partial(jax.jit, static_argnames=("n_steps", "integrator", "dtype", "factor_keys"))
def _batch_advance(params, x0s, factors, carry, k0, dt, eps, blowup, tail_steps, *, n_steps, integrator, dtype,
                   factor_keys):
    """One time segment of the scan for a chunk of samples (vmapped); metrics only. The tail
    of the horizon starts at tail_steps * dt, computed in ``dtype`` as the single scan does."""
    dt, eps, blowup = (jnp.asarray(v, dtype) for v in (dt, eps, blowup))
    tail_start = tail_steps * dt

    def one(x0, fac, c):
        p = _sample_params(params, x0, fac, factor_keys, dtype)
        return advance(p, c, k0, dt, 0.0, eps, blowup, tail_start, n_steps=n_steps, integrator=integrator,
                       save=False, dtype=dtype)[0]

    return jax.vmap(one)(x0s, factors, carry)


@functools.partial(jax.jit, static_argnames=("n_steps", "dtype", "factor_keys"))
def _batch_finish(params, x0s, factors, carry, dt, eps, *, n_steps, dtype, factor_keys):
    dt, eps = jnp.asarray(dt, dtype), jnp.asarray(eps, dtype)

    def one(x0, fac, c):
        p = _sample_params(params, x0, fac, factor_keys, dtype)
        return finish(p, c, dt, 0.0, eps, n_steps=n_steps, dtype=dtype)[0]

    return jax.vmap(one)(x0s, factors, carry)


def balanced_chunk(count: int, chunk: int, n_devices: int) -> int:
    """The chunk size actually used: as even as possible across ceil(count / chunk) calls
    (so the last chunk is not mostly padding), rounded up to a multiple of the devices."""
    calls = -(-count // max(1, chunk))
    per_call = -(-count // calls)
    return -(-per_call // n_devices) * n_devices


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


def run_batch(params, x0s, *, t1: float = 10.0, dt: float = 1e-3, eps: float = 0.02,
              blowup: float = DEFAULT_BLOWUP, integrator: str = "rk4", dtype=None, chunk: int = 4096,
              segment: int = 250, devices=None, plant_factors: dict | None = None, progress=None) -> dict:
    """Per-sample metrics for every initial state in ``x0s`` (N, n), as numpy arrays.

    The horizon is run in time segments of ``segment`` steps. Between segments, samples that
    have diverged are dropped and the survivors are packed into full chunks, so a diverged
    sample stops costing work at the end of the segment in which it failed. Each sample's
    statuses, settling and divergence times are those of one uninterrupted scan (the carry
    passes through unchanged), whatever the chunk, segment or device count; other floats agree
    to rounding (~1e-13: a repacked sample may sit in another SIMD lane).

    Args:
      params: the ParamSet (its x0 is replaced by each sample).
      x0s: initial states, shape (N, n).
      chunk: at most this many samples per compiled call (balanced across calls and rounded
        up to a multiple of the device count, see :func:`balanced_chunk`); the last chunk
        is padded, so every call has one shape and compiles once (twice when ``segment``
        does not divide the number of steps: the last segment is shorter).
      segment: steps per time segment (compaction interval).
      devices: the devices to shard the sample axis over (default ``jax.devices()``).
      plant_factors: optional {constant name: (N,) multiplicative factors}, a robustness
        axis over plant parameters (e.g. m and L perturbed per sample).
      progress: callable receiving a line every few time segments (about ten in all).

    Returns:
      dict with status (N,) int, settling_time, effort, peak_u, t_fail (N,),
      final_abs, tail_max (N, n), runaway (N,) int; the run's devices, seconds, n_steps and
      steps_simulated (sample-steps actually run, padding and diverged samples excluded).
    """
    x0s = np.asarray(x0s, np.float64)
    count, n = x0s.shape
    if n != params.n:
        raise ValueError(f"initial states have {n} components, the plant has n = {params.n}")
    if segment < 1:
        raise ValueError(f"segment = {segment}: must be at least 1 step")
    devices = list(devices or jax.devices())
    dtype = jnp.dtype(dtype or default_dtype())
    n_steps = n_steps_for(t1, dt)
    chunk = balanced_chunk(count, chunk, len(devices))
    keys = tuple(sorted(plant_factors or {}))
    factors = np.ones((count, len(keys)))
    for j, key in enumerate(keys):
        if key not in params.plant_constants:
            raise ValueError(f"plant factor {key!r}: the plant has constants {sorted(params.plant_constants)}")
        factors[:, j] = np.asarray(plant_factors[key], np.float64).reshape(count)
    mesh = _mesh(devices)
    sample_sharding = NamedSharding(mesh, PartitionSpec("batch"))
    params_dev = jax.device_put(params, NamedSharding(mesh, PartitionSpec()))
    x0s_d, factors_d = x0s.astype(dtype), factors.astype(dtype)
    put = functools.partial(jax.device_put, device=sample_sharding)
    static = dict(dtype=dtype, factor_keys=keys)

    def chunks(index):
        for lo in range(0, index.size, chunk):
            part = index[lo:lo + chunk]
            yield part, _padded(part, chunk)

    def gathered(tree, idx):
        return jax.tree_util.tree_map(lambda a: put(a[idx]), tree)

    start_time = time.perf_counter()
    everyone = np.arange(count)
    carry = None
    for part, idx in chunks(everyone):
        out = _batch_start(params_dev, put(x0s_d[idx]), put(factors_d[idx]), **static)
        if carry is None:
            carry = jax.tree_util.tree_map(lambda a: np.zeros((count,) + a.shape[1:], a.dtype), out)
        _scatter(carry, part, out)
    simulated = 0
    plan = segments(n_steps, segment)
    report_every = -(-len(plan) // 10)  # at most about ten progress lines
    for j, (k0, length) in enumerate(plan):
        alive = np.flatnonzero(carry.acc.alive)
        if alive.size == 0:
            break
        for part, idx in chunks(alive):
            out = _batch_advance(params_dev, put(x0s_d[idx]), put(factors_d[idx]), gathered(carry, idx), k0, dt, eps,
                                 blowup, 0.9 * n_steps, n_steps=length, integrator=integrator, **static)
            _scatter(carry, part, out)
        simulated += alive.size * length
        if progress and ((j + 1) % report_every == 0 or j + 1 == len(plan)):
            elapsed = time.perf_counter() - start_time
            progress(f"  t = {(k0 + length) * dt:g}/{t1:g} s: {int(carry.acc.alive.sum())} of {count} samples alive, "
                     f"{elapsed:.1f} s, {simulated / elapsed:.3g} trajectory-steps/s simulated")
    parts = []
    for part, idx in chunks(everyone):
        out = _batch_finish(params_dev, put(x0s_d[idx]), put(factors_d[idx]), gathered(carry, idx), dt, eps,
                            n_steps=n_steps, **static)
        parts.append(jax.tree_util.tree_map(lambda a, m=part.size: np.asarray(a)[:m], out))
    joined = {f: np.concatenate([getattr(p, f) for p in parts]) for f in parts[0]._fields}
    joined["seconds"] = time.perf_counter() - start_time
    joined["devices"] = [str(d) for d in devices]
    joined["n_steps"] = n_steps
    joined["steps_simulated"] = simulated
    return joined


# --- statistics and the verdict --------------------------------------------------------------


def _stats(values):
    values = np.asarray(values, np.float64)
    if values.size == 0:
        return None
    return {"max": float(np.max(values)), "p95": float(np.percentile(values, 95)),
            "median": float(np.median(values)), "mean": float(np.mean(values)), "min": float(np.min(values))}


def statistics(results: dict) -> dict:
    """Counts by status; settling time and effort over the settled samples only."""
    status = results["status"]
    settled = status == SETTLED
    counts = {name: int(np.sum(status == k)) for k, name in enumerate(STATUS_NAMES)}
    n = results["final_abs"].shape[1]
    names = component_names(n)
    runaway = results["runaway"][status == DIVERGED]
    return {
        "count": int(status.size),
        "counts": counts,
        "fraction_settled": float(np.mean(settled)) if status.size else 0.0,
        "settling_time": _stats(results["settling_time"][settled]),
        "effort": _stats(results["effort"][settled]),
        "peak_u": _stats(results["peak_u"][settled]),
        "first_divergence_time": _stats(results["t_fail"][status == DIVERGED]),
        "runaway": {names[k]: int(np.sum(runaway == k)) for k in np.unique(runaway)} if runaway.size else {},
    }


def norm_bins(x0s, results, n_bins: int = 8) -> list:
    """Settling time against ||x0||: equal-width bins from the smallest to the largest norm."""
    norms = np.linalg.norm(np.asarray(x0s), axis=1)
    edges = np.linspace(norms.min(), norms.max(), n_bins + 1) if norms.size else np.zeros(n_bins + 1)
    which = np.clip(np.searchsorted(edges, norms, side="right") - 1, 0, n_bins - 1)
    status = results["status"]
    out = []
    for b in range(n_bins):
        sel = which == b
        settled = sel & (status == SETTLED)
        st = results["settling_time"][settled]
        out.append({
            "lo": float(edges[b]), "hi": float(edges[b + 1]), "count": int(sel.sum()),
            "settled": int(settled.sum()), "not_settled": int((sel & (status == NOT_SETTLED)).sum()),
            "diverged": int((sel & (status == DIVERGED)).sum()),
            "max_settling_time": float(st.max()) if st.size else None,
            "median_settling_time": float(np.median(st)) if st.size else None,
        })
    return out


def verdict(x0s, results, n_bins: int = 8, flat_tolerance: float = 1.25) -> dict:
    """Bounded and flat, growing, or not stable beyond a radius; in plain words.

    growth = worst settling time in the largest-norm bin with settled samples over that in
    the smallest-norm one. ``flat`` means growth <= ``flat_tolerance`` and every sample
    settled. The failure radius is the smallest ||x0|| of a sample that did not settle.
    """
    bins = norm_bins(x0s, results, n_bins)
    # bins whose worst sample needed time to settle (a bin of states starting inside the band
    # has settling time 0, and a ratio against 0 says nothing)
    with_settled = [b for b in bins if b["max_settling_time"]]
    growth = (with_settled[-1]["max_settling_time"] / max(with_settled[0]["max_settling_time"], 1e-12)
              if len(with_settled) >= 2 else None)
    norms = np.linalg.norm(np.asarray(x0s), axis=1)
    failed = results["status"] != SETTLED
    radius = float(norms[failed].min()) if failed.any() else None
    # every sample with a smaller norm settled: the failure radius, or the largest norm tried
    all_settled_radius = radius if failed.any() else float(norms.max())
    if failed.any():
        kind = "not stable beyond a radius"
        n_div = int(np.sum(results["status"] == DIVERGED))
        text = (f"not stable beyond ||x0|| = {radius:.3g}: {int(failed.sum())} of {failed.size} samples did not "
                f"settle ({n_div} diverged)")
    elif growth is not None and growth <= flat_tolerance:
        kind, text = "bounded and flat", f"bounded and flat: worst settling time grows x{growth:.2f} from the smallest to the largest ||x0|| bin"
    elif growth is not None:
        kind, text = "growing", f"growing: worst settling time grows x{growth:.2f} from the smallest to the largest ||x0|| bin"
    else:
        kind, text = "undetermined", "too few settled samples to compare bins"
    if failed.any() and growth is not None:
        text += f"; among settled samples the worst settling time grows x{growth:.2f} across ||x0|| bins"
    return {"kind": kind, "text": text, "growth": growth, "failure_radius": radius,
            "all_settled_radius": all_settled_radius, "bins": bins}


# --- the library call ------------------------------------------------------------------------


def montecarlo(params, sampling: Sampling = Sampling(), *, count: int = 1000, seed: int = 0, t1: float = 10.0,
               dt: float = 1e-3, eps: float = 0.02, compare_finite_time: bool = False, chunk: int = 4096,
               dtype=None, devices=None, plant_factors: dict | None = None, n_bins: int = 8,
               progress=None) -> dict:
    """Sample initial states, run them, and summarise (the ``fxt montecarlo`` library call).

    Returns:
      {"x0": (N, n), "results": per-sample arrays, "summary": counts, statistics, verdict,
       devices, throughput; and "finite_time": the same for the Section 4 controller when
       ``compare_finite_time``}.
    """
    from fxt_jax.theory import theorem1

    x0s = sample_initial_states(sampling, params.n, count, seed)
    runs = {"fixed-time": params} if params.controller == "fixed-time" else {params.controller: params}
    if compare_finite_time and params.controller != "finite-time":
        runs["finite-time"] = params.replace(controller="finite-time")
    out = {"x0": x0s}
    for label, p in runs.items():
        if progress:
            progress(f"{label}: {len(x0s)} initial states, {t1:g} s at dt = {dt:g}")
        res = run_batch(p, x0s, t1=t1, dt=dt, eps=eps, chunk=chunk, dtype=dtype, devices=devices,
                        plant_factors=plant_factors, progress=progress)
        summary = statistics(res)
        summary["verdict"] = verdict(x0s, res, n_bins)
        summary["devices"] = res["devices"]
        summary["seconds"] = res["seconds"]
        summary["trajectory_steps_per_second"] = len(x0s) * res["n_steps"] / res["seconds"]
        out[label] = {"results": res, "summary": summary}
    bound = theorem1(params)
    out["theory"] = {"T": bound.T, "failing": [c.name for c in bound.conditions if not c.holds]}
    out["sampling"] = dataclasses.asdict(sampling) | {"count": len(x0s), "seed": seed, "t1": t1, "dt": dt, "eps": eps}
    return out
