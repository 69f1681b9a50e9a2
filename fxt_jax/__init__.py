"""fxt-jax: the adaptive fuzzy fixed-time controller of the seed paper as a pure, jitted,
differentiable JAX closed loop.

Library calls (one per CLI command)::

    import fxt_jax
    p = fxt_jax.presets.get("paper-case1")
    traj = fxt_jax.simulate(p, t1=20.0, dt=1e-3)          # fxt simulate
    fxt_jax.metrics.summary_to_dict(traj.summary)
    fxt_jax.bound(p)                                   # fxt bound
    fxt_jax.reproduce("out/reproduce")                 # fxt reproduce
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fxt-jax")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "unknown"

from fxt_jax import metrics, params, presets, theory  # noqa: E402
from fxt_jax.params import ParamSet, from_dict, load_json, save_json, to_dict, with_damped_observer  # noqa: E402
from fxt_jax.reproduce import reproduce  # noqa: E402
from fxt_jax.simulation import Trajectory, simulate, summarize  # noqa: E402
from fxt_jax.theory import theorem1 as bound  # noqa: E402

__all__ = [
    "ParamSet", "Trajectory", "bound", "from_dict", "load_json", "metrics", "params", "presets",
    "reproduce", "save_json", "simulate", "summarize", "theory", "to_dict", "with_damped_observer",
]
