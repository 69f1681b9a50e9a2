"""The global phase: a population over the tuner's search space, scored by the exact metric.

Gradient descent on the settling surrogate only refines: from a start that settles nothing
its gradient is nearly flat, and it stays near the basin it starts in. So before it, a
Latin-hypercube population over wide ranges of the tuned keys (several decades for the
positive gains; observer damping follows delta at the start's damping ratio, as in the
gradient phase) is simulated on the training batch, vmapped over candidates and states, and
scored by an exact cost; the best candidate, the start included, is where gradient descent
begins. A baseline's textbook family (``tuning.textbook``: PID pole placement, ADRC
bandwidths, super-twisting over a Lipschitz bound) joins the population whole, right after the
start, so the search begins no worse than the grid an engineer would try first. Everything is
reproducible from the seed.

Exact cost of one trajectory (lower is better): its settling time plus w_e times its effort
when it settled; t1 plus its mean log-distance to the band when it did not (so candidates
that settle nothing are still ranked by how close they get); 2 t1 plus the blow-up level's
log-distance when it diverged. Aggregated over the batch like the objective.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from fxt_jax.model.registry import get_controller
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.scenario import spec_key, spec_of_key
from tuning import textbook
from tuning.objective import Objective, aggregate, per_sample
from tuning.space import assign, from_unconstrained, to_unconstrained

# (scale, lo, hi) of each key in the constrained space: "log" draws log-uniformly, "b" draws
# the fraction -b n uniformly, "beta" draws beta - 1 log-uniformly
RANGES = {
    "psi": ("log", 1e-3, 1e2),
    "ell": ("log", 1e-3, 1e1),
    "mu": ("log", 1e-1, 1e2),
    "delta": ("log", 1e-1, 1e3),
    "gamma": ("log", 1e-2, 1e2),
    "kappa": ("log", 0.3, 10.0),
    "observer_damping": ("log", 1e-1, 1e2),
    "b": ("b", 0.02, 0.98),
    "beta": ("beta", 1e-2, 1.0),
}
CHUNK = 16  # candidates per compiled call


def range_of(base, key: str) -> tuple:
    """(scale, lo, hi) of ``key``: :data:`RANGES` for the paper's keys, the controller's own
    log-uniform range (``Gain.lo``, ``Gain.hi``) for a baseline's gain."""
    if key in base.gains:
        gain = {g.key: g for g in get_controller(base.controller).gains(base.n)}[key]
        return ("log", gain.lo, gain.hi)
    return RANGES[key]


class GlobalPhase(NamedTuple):
    """What :func:`search` found.

    Attributes:
      best: the unconstrained parameters of the best candidate (dict of arrays).
      candidates: how many were drawn (the start included).
      best_index: its index among the candidates (0 is the start itself, then the textbook
        grid's points, then the Latin hypercube).
      final_index: its index among the finalists (``scores``, ``settled``).
      scores: the exact score of each finalist on the whole batch (the first is the start).
      settled: how many batch states each finalist settled.
      evaluations: trajectories simulated, in whole-horizon equivalents.
      seconds: wall time.
    """

    best: dict
    candidates: int
    best_index: int
    final_index: int
    scores: np.ndarray
    settled: np.ndarray
    evaluations: int
    seconds: float
    textbook: tuple = ()

    def record(self, batch: int) -> dict:
        """JSON-ready summary for provenance and the report."""
        i, grid = self.best_index, self.textbook
        return {
            "candidates": self.candidates,
            "textbook_points": len(grid),
            "finalists": int(self.scores.size),
            "best_index": i,
            "chosen": "the start"
            if i == 0
            else (grid[i - 1] if i <= len(grid) else f"candidate {i}"),
            "best_score": float(self.scores[self.final_index]),
            "start_score": float(self.scores[0]),
            "best_settled": f"{int(self.settled[self.final_index])}/{batch}",
            "start_settled": f"{int(self.settled[0])}/{batch}",
            "evaluations": self.evaluations,
            "seconds": round(self.seconds, 1),
        }


def latin_hypercube(count: int, dims: int, seed: int) -> np.ndarray:
    """``count`` points in [0, 1)^dims, one in each of ``count`` strata of every axis."""
    rng = np.random.default_rng([seed, 3])
    strata = np.stack([rng.permutation(count) for _ in range(dims)], axis=1)
    return (strata + rng.uniform(size=(count, dims))) / count


def _value(u, scale, lo, hi, n):
    if scale == "log":
        return np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo)))
    if scale == "b":
        return -(lo + u * (hi - lo)) / n
    return 1.0 + np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo)))  # beta


def candidates(base, names, count: int, seed: int) -> tuple:
    """(unconstrained parameters of the candidates with a leading axis, the textbook grid's
    labels): ``base`` itself first, then a baseline's textbook grid (``tuning.textbook``; none
    for the paper's laws), then ``count - 1`` points of a Latin hypercube over :data:`RANGES`."""
    start = to_unconstrained(base, names)
    sizes = {k: int(np.size(start[k])) for k in names}
    u = latin_hypercube(max(count - 1, 1), sum(sizes.values()), seed)
    out, col = {}, 0
    for k in names:
        scale, lo, hi = range_of(base, k)
        values = _value(u[:, col : col + sizes[k]], scale, lo, hi, base.n)
        col += sizes[k]
        drawn = to_unconstrained(
            assign(base, {k: values.reshape((-1,) + np.shape(start[k]))}, False), (k,)
        )
        out[k] = np.concatenate([np.asarray(start[k])[None], drawn[k]])[:count]
    grid, labels = textbook.candidates(base, names)
    if grid is not None:
        out = {k: np.concatenate([v[:1], grid[k], v[1:]]) for k, v in out.items()}
    return out, labels


def exact_costs(summary, soft, obj: Objective) -> jnp.ndarray:
    """The exact cost of each trajectory (module docstring)."""
    t1 = obj.sim.t1
    far = jnp.log1p(obj.soft.alive_level / obj.sim.eps)
    settled = summary.settling_time + obj.w_effort * summary.effort
    return jnp.where(
        summary.status == int(Status.SETTLED),
        settled,
        jnp.where(summary.status == int(Status.DIVERGED), 2 * t1 + far, t1 + soft.distance / t1),
    )


@functools.lru_cache(maxsize=8)
def _scores_program(obj: Objective, keep_ratio: bool, scenario: str | None):
    """The compiled scoring of a chunk of candidates for one structure (the objective, the
    scenario's JSON); the start set, the states and their draws are arguments, so the global
    phase's rounds, the selection phase and later runs of the same structure share it."""
    spec = spec_of_key(scenario)

    @jax.jit
    def scores_of(z_chunk, states, w_arrays, base):
        w = None if w_arrays is None else (spec, *w_arrays)

        def one(z):
            params = from_unconstrained(base, z, keep_ratio)
            _, summary, soft = per_sample(params, states, obj, w)
            costs = exact_costs(summary, soft, obj)
            return aggregate(costs, obj), jnp.sum(summary.status == int(Status.SETTLED))

        return jax.vmap(one)(z_chunk)

    return scores_of


def scores(base, obj, zs, x0s, world, keep_ratio):
    """(scores (P,), settled counts (P,)) of the candidates ``zs`` on the states ``x0s``."""
    count = next(iter(zs.values())).shape[0]
    devices = jax.local_devices() if jax.process_count() == 1 else jax.local_devices()[:1]
    used = max(d for d in range(1, len(devices) + 1) if CHUNK % d == 0)
    spread = NamedSharding(Mesh(np.asarray(devices[:used]), ("c",)), PartitionSpec("c"))

    scores_of = _scores_program(obj, keep_ratio, spec_key(None if world is None else world[0]))
    costs, settled = [], []
    for lo in range(0, count, CHUNK):
        part = {k: v[lo : lo + CHUNK] for k, v in zs.items()}
        size = next(iter(part.values())).shape[0]
        padded = {
            k: np.concatenate([v, np.repeat(v[:1], CHUNK - size, axis=0)]) for k, v in part.items()
        }
        arrays = None if world is None else world[1:]
        s, m = scores_of(jax.device_put(padded, spread), jnp.asarray(x0s), arrays, base)
        costs.append(np.asarray(s)[:size])
        settled.append(np.asarray(m)[:size])
    costs = np.concatenate(costs)
    return np.where(np.isfinite(costs), costs, np.inf), np.concatenate(settled)


def _subset(world, index):
    """The scenario batch ``world`` (spec, constants, World) at the states ``index``."""
    if world is None:
        return None
    spec, values, worlds = world
    pick = lambda a: a[index]  # noqa: E731
    return spec, jax.tree_util.tree_map(pick, values), jax.tree_util.tree_map(pick, worlds)


def _refined(zs: dict, screen: np.ndarray, count: int, rng) -> dict:
    """``count`` new candidates drawn from a Gaussian fitted (in the unconstrained space) to the
    best eighth of those screened so far: a cross-entropy step towards where they were good."""
    elite = np.argsort(screen, kind="stable")[: max(4, screen.size // 8)]
    out = {}
    for k, v in zs.items():
        flat = v.reshape(v.shape[0], -1)[elite]
        mean, std = flat.mean(axis=0), np.maximum(flat.std(axis=0), 0.1)
        draw = mean + std * rng.standard_normal((count, flat.shape[1]))
        out[k] = np.clip(draw, -30.0, 30.0).reshape((count,) + v.shape[1:])
    return out


ROUNDS = 3  # screening rounds: the first population, then cross-entropy steps around its best


def total_candidates(count: int, grid: int, rounds: int = ROUNDS) -> int:
    """How many candidates :func:`search` scores: the start, ``count - 1`` Latin-hypercube
    ones and a ``grid`` of textbook points, and ``count`` more per further round where there is
    a screening at all (more of them than the final meets)."""
    screening = count + grid > max(2, -(-count // 4))
    return count + grid + (rounds - 1) * count * screening


def search(
    base, names, obj: Objective, x0s, world, count: int, seed: int, keep_ratio=True, rounds=ROUNDS
):
    """Score candidates on the batch ``x0s`` (with its scenario ``world``, as the objective
    takes it) and return a :class:`GlobalPhase`.

    Screening: the start, a baseline's textbook grid and ``count - 1`` Latin-hypercube
    candidates (:func:`candidates`) are simulated on a
    quarter of the states over half the horizon, ranked by the exact cost (those that
    settle nothing by their log-distance); each of the ``rounds - 1`` further rounds draws
    ``count`` more around the best eighth so far (a cross-entropy step) and screens them
    too. Final: the best quarter of ``count`` screened candidates, the start always among them,
    meet the whole batch over the whole horizon; the one that settles most of it wins, the
    lowest score among those (with an effort weight, a set that settles can score worse than
    one that only comes close).
    """
    started = time.perf_counter()
    obj = obj.replace(checkpoint="none")
    zs, grid = candidates(base, names, count, seed)
    states = np.asarray(x0s)
    keep = max(2, -(-count // 4))
    evaluations = 0
    if count + len(grid) > keep:
        n_steps = obj.sim.n_steps
        short = obj.replace(sim=obj.sim.replace(t1=obj.sim.t0 + max(1, n_steps // 2) * obj.sim.dt))
        few = np.arange(min(len(states), max(4, len(states) // 4)))
        rng = np.random.default_rng([seed, 4])

        def screened(z):
            return scores(base, short, z, states[few], _subset(world, few), keep_ratio)[0]

        screen = screened(zs)
        for _ in range(rounds - 1):
            more = _refined(zs, screen, count, rng)
            screen = np.concatenate([screen, screened(more)])
            zs = {k: np.concatenate([zs[k], more[k]]) for k in zs}
        evaluations += screen.size * few.size * (short.sim.n_steps / n_steps)
        order = np.argsort(screen, kind="stable")
        chosen = np.concatenate([[0], [i for i in order if i != 0][: keep - 1]])
    else:
        chosen = np.arange(count + len(grid))
    finalists = {k: v[chosen] for k, v in zs.items()}
    final, settled = scores(base, obj, finalists, states, world, keep_ratio)
    evaluations += chosen.size * len(states)
    # most states settled first, then the lowest score; ties go to the lowest index (the start)
    best = int(np.lexsort((np.arange(final.size), final, -settled))[0])
    return GlobalPhase(
        best={k: np.asarray(v[best]) for k, v in finalists.items()},
        candidates=int(next(iter(zs.values())).shape[0]),
        best_index=int(chosen[best]),
        final_index=best,
        scores=final,
        settled=settled,
        evaluations=int(round(evaluations)),
        seconds=time.perf_counter() - started,
        textbook=grid,
    )
