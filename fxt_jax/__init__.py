"""fxt-jax: the adaptive fuzzy fixed-time control of the seed paper as a pure, jitted,
differentiable JAX closed loop.

One library call per command (``import fxt_jax`` imports no plotting library)::

    import fxt_jax
    p = fxt_jax.presets.get("paper-case1-damped")
    traj = fxt_jax.simulate(p, t1=20.0, dt=1e-3)                         # fxt simulate
    r = fxt_jax.rollout(p, fxt_jax.SimOptions(t1=10.0))                  # the one engine
    mc = fxt_jax.montecarlo(p, fxt_jax.Sampling("box", 3.0), count=1000)  # fxt montecarlo
    w = fxt_jax.falsify(p, fxt_jax.FalsifyConfig(budget=400))            # fxt falsify
    c = fxt_jax.region(p, r_max=5.0)                                     # fxt region
    t = fxt_jax.compare({"a": p, "b": fxt_jax.presets.get("tuned-case1")})  # fxt compare
    fxt_jax.bound(p)                                                     # fxt bound
    fxt_jax.reproduce("out/reproduce")                                   # fxt reproduce

Tuning (``fxt tune``) is the separate package ``tuning`` (``tuning.tune``), built on this one.

The house, lower folders never importing higher ones: ``errors``, ``io`` (writers, host
configuration), ``model`` (the paper's equations), ``plants``, ``params``, ``sim`` (one
trajectory), ``analysis`` (many trajectories), ``search`` (worst cases), ``report``
(figures and files), ``export`` (the controller as C99 and numpy code, ``fxt export``;
``import fxt_jax.export``), ``cli``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fxt-jax")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "unknown"

from fxt_jax.analysis.batch import BatchResult, run_batch  # noqa: E402
from fxt_jax.analysis.compare import Comparison, compare  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling  # noqa: E402
from fxt_jax.analysis.montecarlo import MonteCarlo, montecarlo  # noqa: E402
from fxt_jax.errors import InputError  # noqa: E402
from fxt_jax.model.theory import BoundReport  # noqa: E402
from fxt_jax.model.theory import theorem1 as bound  # noqa: E402
from fxt_jax.params import presets  # noqa: E402
from fxt_jax.params.files import load_json, save_json  # noqa: E402
from fxt_jax.params.paramset import ParamError, ParamSet, with_damped_observer  # noqa: E402
from fxt_jax.params.schema import from_dict, to_dict  # noqa: E402
from fxt_jax.plants.plant import Plant, PlantError  # noqa: E402
from fxt_jax.plants.registry import get_plant, load_plant_file, register_plant  # noqa: E402
from fxt_jax.report.reproduce import reproduce  # noqa: E402
from fxt_jax.report.writers import write_montecarlo, write_simulation  # noqa: E402
from fxt_jax.search.falsify import Falsification, FalsifyConfig, falsify  # noqa: E402
from fxt_jax.search.region import RegionCertificate, region  # noqa: E402
from fxt_jax.sim.engine import rollout, simulate, summarize  # noqa: E402
from fxt_jax.sim.metrics import Status, Summary, summary_to_dict  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.sim.results import Rollout, Trajectory  # noqa: E402
from fxt_jax.sim.scenario import ScenarioSpec, load_spec  # noqa: E402

__all__ = [
    "BatchResult",
    "BoundReport",
    "Comparison",
    "FalsifyConfig",
    "Falsification",
    "InputError",
    "MonteCarlo",
    "ParamError",
    "ParamSet",
    "Plant",
    "PlantError",
    "RegionCertificate",
    "Rollout",
    "Sampling",
    "ScenarioSpec",
    "SimOptions",
    "Status",
    "Summary",
    "Trajectory",
    "bound",
    "compare",
    "falsify",
    "from_dict",
    "get_plant",
    "load_json",
    "load_plant_file",
    "load_spec",
    "montecarlo",
    "presets",
    "region",
    "register_plant",
    "reproduce",
    "rollout",
    "run_batch",
    "save_json",
    "simulate",
    "summarize",
    "summary_to_dict",
    "to_dict",
    "with_damped_observer",
    "write_montecarlo",
    "write_simulation",
]
