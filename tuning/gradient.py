"""How the tuner takes its gradient, and where its batch runs.

Forward mode (``jax.jvp`` pushed along each tuned scalar, vmapped: the primal runs once and
nothing is stored for a backward pass, so memory does not grow with the horizon) when few
scalars are tuned; reverse mode (``jax.value_and_grad`` through the checkpointed scan) when
many are, or when adversarial states need the gradient with respect to every initial state.
Both give the same gradient to rounding (tests/test_tuning.py). :func:`step_programs` are
the step's compiled programs, cached by structure.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from fxt_jax.sim.resources import gradient_bytes, require_memory
from fxt_jax.sim.scenario import spec_of_key
from tuning.objective import loss
from tuning.space import to_unconstrained

GRADIENT_MODES = ("auto", "forward", "reverse")
FORWARD_MAX_SCALARS = 16  # forward mode costs one tangent per tuned scalar


def scalar_count(z) -> int:
    """Number of scalars in the unconstrained parameters ``z``."""
    return sum(int(np.size(v)) for v in z.values())


def batch_mesh(batch: int) -> Mesh:
    """The devices a training batch of ``batch`` states is split over along the sample axis:
    as many of this process's devices as divide it evenly (each CPU device is one thread, so
    2 devices halve a step's time). Under jax.distributed every process tunes the same
    replicated batch on its first device."""
    devices = jax.local_devices() if jax.process_count() == 1 else jax.local_devices()[:1]
    used = max(d for d in range(1, len(devices) + 1) if batch % d == 0)
    return Mesh(np.asarray(devices[:used]), ("batch",))


def placed(tree, mesh: Mesh, spec: PartitionSpec = PartitionSpec()):
    """``tree`` on ``mesh`` (replicated by default): the optimiser state, z and the batch keep
    one placement from step to step, so the gradient compiles once."""
    return jax.device_put(tree, NamedSharding(mesh, spec))


def gradient_mode(cfg, z) -> str:
    """``cfg.gradient`` (a TuneConfig's) resolved for the unconstrained parameters ``z``:
    ``"auto"`` is forward
    mode for at most FORWARD_MAX_SCALARS scalars without adversarial states, else reverse."""
    if cfg.gradient != "auto":
        return cfg.gradient
    few = scalar_count(z) <= FORWARD_MAX_SCALARS
    return "forward" if few and not cfg.adversarial else "reverse"


def value_and_forward_grad(fun):
    """``jax.value_and_grad(fun, has_aux=True)`` in forward mode, for a scalar ``fun(z, *args)
    -> (value, aux)`` of a small pytree z: one ``jax.jvp`` per scalar of z along the unit
    vectors, vmapped, so the primal runs once and the tangents ride along with it."""

    def wrapped(z, *args):
        flat, unravel = ravel_pytree(z)

        def push(tangent):
            return jax.jvp(lambda v: fun(unravel(v), *args), (flat,), (tangent,), has_aux=True)

        value, tangents, aux = jax.vmap(push)(jnp.eye(flat.size, dtype=flat.dtype))
        first = jax.tree_util.tree_map(lambda a: a[0], (value, aux))
        return first, unravel(tangents)

    return wrapped


def value_and_gradient(fun, mode: str, with_states: bool = False):
    """Jitted ``((value, aux), gradient)`` of ``fun(z, x0s, *rest) -> (value, aux)``: in
    forward mode with respect to z, in reverse mode with respect to z (and to the states
    x0s as well when ``with_states``, for the adversarial states)."""
    if mode == "forward":
        return jax.jit(value_and_forward_grad(fun))
    return jax.jit(jax.value_and_grad(fun, argnums=(0, 1) if with_states else 0, has_aux=True))


def optimiser(clip: float, lr: float):
    """Adam on the unconstrained parameters, after clipping the gradient's global norm."""
    return optax.chain(optax.clip_by_global_norm(clip), optax.adam(lr))


@functools.lru_cache(maxsize=8)
def step_programs(mode: str, with_states: bool, obj, keep_ratio: bool, scenario, clip, lr):
    """(value_and_grad, apply): the gradient step's compiled programs for one structure (the
    gradient mode, the objective, the scenario's JSON, the optimiser). The start set, the
    states and their draws are arguments, so another run of the same structure (a resumed
    run, a sweep's next weight, a test's second run) reuses them instead of compiling anew."""
    spec = spec_of_key(scenario)
    adam = optimiser(clip, lr)

    def objective(zz, x0s, w, start_set):
        world = None if w is None else (spec, *w)
        return loss(zz, start_set, x0s, obj, keep_ratio, world)

    @jax.jit
    def apply(zz, state, grads):
        updates, state = adam.update(grads, state, zz)
        return optax.apply_updates(zz, updates), state

    return value_and_gradient(objective, mode, with_states), apply


def affordable_mode(base, cfg) -> str:
    """The gradient mode of ``cfg`` (resolved) for ``base``; InputError naming the larger
    share of the batch (``--n`` or ``--adversarial``) where reverse mode's stored carries
    would not fit in memory."""
    mode = gradient_mode(cfg, to_unconstrained(base, cfg.tune))
    if mode == "reverse":
        blamed = "adversarial" if cfg.adversarial > cfg.n else "n"
        require_memory(
            gradient_bytes(cfg.n + cfg.adversarial, cfg.objective.sim.n_steps, base.n),
            f"TuneConfig.{blamed}",
            getattr(cfg, blamed),
            "a smaller batch, a shorter training horizon, a larger dt"
            + ("" if cfg.adversarial else " or --gradient forward (nothing stored per step)"),
        )
    return mode
