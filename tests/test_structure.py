"""The house in layers: configs own their defaults and validation, one rollout engine, no
import back up, no module too long."""

import argparse
import ast
import pathlib

import numpy as np
import pytest

from fxt_jax.analysis.initial_states import Sampling
from fxt_jax.cli import build_parser
from fxt_jax.errors import InputError
from fxt_jax.params import presets
from fxt_jax.sim.engine import Plan, Rollout, rollout
from fxt_jax.sim.metrics import STATUS_NAMES, Status
from fxt_jax.sim.options import SimOptions
from tuning.command_checks import effort_weights
from tuning.objective import Objective
from tuning.tuner import TuneConfig

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_core_never_imports_tuning_and_library_never_imports_the_cli():
    for path in (ROOT / "fxt_jax").rglob("*.py"):
        mods = set(_imports(path))
        assert not any(m == "tuning" or m.startswith("tuning.") for m in mods), path
        if "cli" not in path.parts:
            assert not any(m.startswith("fxt_jax.cli") for m in mods), path
    for path in (ROOT / "tuning").glob("*.py"):
        if not path.name.startswith("command"):  # command*.py: the CLI layer of tuning
            assert not any(m.startswith("fxt_jax.cli") for m in _imports(path)), path


def test_no_module_over_400_lines():
    for path in [*(ROOT / "fxt_jax").rglob("*.py"), *(ROOT / "tuning").glob("*.py")]:
        assert len(path.read_text().splitlines()) <= 400, path


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"dt": 0.0}, "SimOptions.dt"),
        ({"dt": float("nan")}, "SimOptions.dt"),
        ({"t1": float("inf")}, "SimOptions.t1"),
        ({"t1": -1.0}, "SimOptions.t1"),
        ({"dt": 0.3}, "SimOptions.dt"),
        ({"eps": 0.0}, "SimOptions.eps"),
        ({"eps": float("inf")}, "SimOptions.eps"),
        ({"integrator": "rk45"}, "SimOptions.integrator"),
        ({"dtype": "float16"}, "SimOptions.dtype"),
        ({"blowup": -1.0}, "SimOptions.blowup"),
        ({"t1": 1e9, "dt": 1e-3}, "SimOptions.dt"),
        ({"dt": 1e-300}, "SimOptions.dt"),
    ],
)
def test_sim_options_refuse_bad_values_by_field(kwargs, field):
    with pytest.raises(InputError) as exc:
        SimOptions(**kwargs)
    assert exc.value.field == field


def test_sim_options_normalise_dtype_and_count_steps():
    assert (
        SimOptions(dtype=np.float32).dtype == "float32"
        and SimOptions(t1=2.0, dt=5e-4).n_steps == 4000
    )
    assert SimOptions().as_dict()["dtype"] == "float64"  # x64 is on in the tests


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"kind": "cube"}, "Sampling.kind"),
        ({"r1": 0.0}, "Sampling.r1"),
        ({"r1": float("inf")}, "Sampling.r1"),
        ({"kind": "ball", "r1": 1.0, "r0": 2.0}, "Sampling.r0"),
        ({"kind": "grid", "per_axis": 1}, "Sampling.per_axis"),
        ({"kind": "file"}, "Sampling.path"),
    ],
)
def test_sampling_refuses_bad_values_by_field(kwargs, field):
    with pytest.raises(InputError) as exc:
        Sampling(**kwargs)
    assert exc.value.field == field


@pytest.mark.parametrize(
    "make,field",
    [
        (lambda: Objective(effort_weight=float("inf")), "Objective.effort_weight"),
        (lambda: Objective(temperature=0.0), "Objective.temperature"),
        (lambda: Objective(cvar_alpha=1.5), "Objective.cvar_alpha"),
        (lambda: Objective(aggregate="max"), "Objective.aggregate"),
        (lambda: TuneConfig(lr=float("inf")), "TuneConfig.lr"),
        (lambda: TuneConfig(patience=-1), "TuneConfig.patience"),
        (lambda: TuneConfig(n=0), "TuneConfig.n"),
        (lambda: TuneConfig(seed=-1), "TuneConfig.seed"),
        (lambda: TuneConfig(tune=("psi", "zeta")), "TuneConfig.tune"),
        (lambda: TuneConfig(steps=2.5), "TuneConfig.steps"),
    ],
)
def test_tuning_configs_refuse_bad_values_by_field(make, field):
    with pytest.raises(InputError) as exc:
        make()
    assert exc.value.field == field


def _defaults(command):
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return {a.dest: a.default for a in sub.choices[command]._actions}


def test_cli_defaults_are_the_configs_defaults():
    tune, cfg = _defaults("tune"), TuneConfig()
    o = cfg.objective
    assert (
        tune["t1"] is None
    )  # the training horizon follows the controller (tuning.command.horizon_for)
    assert (tune["dt"], tune["eps"], tune["integrator"]) == (
        o.sim.dt,
        o.sim.eps,
        o.sim.integrator,
    )
    assert (tune["temperature"], tune["cvar_alpha"], tune["aggregate"]) == (
        o.temperature,
        o.cvar_alpha,
        o.aggregate,
    )
    # --effort-weight defaults to "not given" (so that --sweep can refuse it) and then
    # means the config's default
    assert tune["effort_weight"] is None
    assert effort_weights(argparse.Namespace(sweep=None, effort_weight=None)) == [o.effort_weight]
    assert (
        tune["n"],
        tune["steps"],
        tune["lr"],
        tune["patience"],
        tune["holdout_n"],
        tune["seed"],
    ) == (cfg.n, cfg.steps, cfg.lr, cfg.patience, cfg.holdout_n, cfg.seed)
    assert tune["tune"] is None and cfg.tune is None  # the controller's own keys (keys_for)
    sim = _defaults("simulate")
    assert (sim["t1"], sim["dt"], sim["eps"]) == (
        SimOptions().t1,
        SimOptions().dt,
        SimOptions().eps,
    )


def test_status_enum_names_the_stored_ints():
    assert [int(s) for s in Status] == [0, 1, 2] and STATUS_NAMES == (
        "settled",
        "not_settled",
        "diverged",
    )
    assert Status(2).label == "diverged"


def test_one_result_type_with_optional_parts():
    p = presets.get("paper-case1-damped")
    plain = rollout(p, SimOptions(t1=0.2))
    saved = rollout(p, SimOptions(t1=0.2), save=True)
    assert isinstance(plain, Rollout) and plain.trajectory is None and plain.soft is None
    assert saved.trajectory.x.shape == (201, 2)
    np.testing.assert_array_equal(
        np.asarray(saved.summary.settling_time), np.asarray(plain.summary.settling_time)
    )
    with pytest.raises(InputError, match="Plan.checkpoint"):
        Plan(checkpoint="everything")
