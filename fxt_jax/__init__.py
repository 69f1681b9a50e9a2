"""fxt-jax: the adaptive fuzzy fixed-time control of the seed paper as a pure, jitted,
differentiable JAX closed loop.

Library calls (one per CLI command)::

    import fxt_jax
    p = fxt_jax.presets.get("paper-case1-damped")
    traj = fxt_jax.simulate(p, t1=20.0, dt=1e-3)                  # fxt simulate
    fxt_jax.metrics.summary_to_dict(traj.summary)
    r = fxt_jax.rollout(p, fxt_jax.SimOptions(t1=10.0))           # the one engine: metrics only
    mc = fxt_jax.montecarlo(p, fxt_jax.Sampling("box", 3.0), count=1000)  # fxt montecarlo
    fxt_jax.bound(p)                                             # fxt bound
    fxt_jax.reproduce("out/reproduce")                           # fxt reproduce

A plant of your own (``fxt_jax.Plant``, docs/user-plant.py)::

    fxt_jax.register_plant(fxt_jax.Plant(name="my-plant", n=2, constants={}, drift=f))
    d = {**fxt_jax.presets.as_dict("paper-case1-damped"), "plant": "my-plant"}
    p = fxt_jax.from_dict({**d, "plant_constants": {}})  # validated, checked at x0

Tuning (``fxt tune``) is the separate package ``tuning``, built on this one.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fxt-jax")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "unknown"

from fxt_jax import metrics, params, presets, schema, theory  # noqa: E402
from fxt_jax.errors import InputError  # noqa: E402
from fxt_jax.metrics import Status  # noqa: E402
from fxt_jax.montecarlo import montecarlo, write_montecarlo  # noqa: E402
from fxt_jax.options import SimOptions  # noqa: E402
from fxt_jax.paramfile import load_json, save_json  # noqa: E402
from fxt_jax.params import ParamError, ParamSet, with_damped_observer  # noqa: E402
from fxt_jax.plant import Plant, PlantError, load_plant_file, register_plant  # noqa: E402
from fxt_jax.reproduce import reproduce  # noqa: E402
from fxt_jax.sampling import Sampling  # noqa: E402
from fxt_jax.schema import from_dict, to_dict  # noqa: E402
from fxt_jax.simulation import Rollout, Trajectory, rollout, simulate, summarize  # noqa: E402
from fxt_jax.theory import theorem1 as bound  # noqa: E402

__all__ = [
    "InputError",
    "ParamError",
    "ParamSet",
    "Plant",
    "PlantError",
    "Rollout",
    "Sampling",
    "SimOptions",
    "Status",
    "Trajectory",
    "bound",
    "from_dict",
    "load_json",
    "load_plant_file",
    "metrics",
    "montecarlo",
    "params",
    "presets",
    "register_plant",
    "reproduce",
    "rollout",
    "save_json",
    "schema",
    "simulate",
    "summarize",
    "theory",
    "to_dict",
    "with_damped_observer",
    "write_montecarlo",
]
