"""fxt-jax: the adaptive fuzzy fixed-time controller of the seed paper as a pure, jitted,
differentiable JAX closed loop.

Library calls (one per CLI command)::

    import fxt_jax
    p = fxt_jax.presets.get("paper-case1")
    traj = fxt_jax.simulation(p, t1=20.0, dt=1e-3)        # fxt simulate
    fxt_jax.metrics.summary_to_dict(traj.summary)
    fxt_jax.bound(p)                                   # fxt bound
    fxt_jax.reproduce("out/reproduce")                 # fxt reproduce
"""

from fxt_jax import metrics, params, presets, theory
from fxt_jax.params import ParamSet, from_dict, load_json, save_json, to_dict, with_damped_observer
from fxt_jax.reproduce import reproduce
from fxt_jax.simulation import Trajectory, simulate, summarize
from fxt_jax.theory import theorem1 as bound

__all__ = [
    "ParamSet", "Trajectory", "bound", "from_dict", "load_json", "metrics", "params", "presets",
    "reproduce", "save_json", "simulate", "summarize", "theory", "to_dict", "with_damped_observer",
]
