"""The controller interface: every controller kind through the same engine, parameter files,
command line and tuner; the paper's laws unchanged by it."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fxt_jax.cli import main
from fxt_jax.model.registry import BASELINES, CONTROLLERS, get_controller
from fxt_jax.params import presets, schema
from fxt_jax.params.baseline_sets import converted, default_gains
from fxt_jax.params.paramset import ParamError
from fxt_jax.sim import engine as sim
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.scenario import ScenarioSpec, fixed
from tuning.config import TuneConfig
from tuning.space import DEFAULT_TUNE, from_unconstrained, keys_for, to_unconstrained

LIMITED = ScenarioSpec("limited", {"u_max": 5.0, "control_period": 0.01, "noise": 1e-3})


@pytest.mark.parametrize("name", BASELINES)
def test_every_baseline_settles_the_arm_from_its_defaults_in_both_loops(name):
    p = presets.get(name)
    assert int(sim.simulate(p, t1=5.0).summary.status) == Status.SETTLED
    q, world = fixed(LIMITED, p, seed=1)
    out = sim.rollout(q, SimOptions(t1=6.0), scenario=LIMITED, world=world)
    assert int(out.summary.status) == Status.SETTLED
    assert float(out.summary.saturation_fraction) > 0  # the limit really binds


@pytest.mark.parametrize("name", BASELINES)
def test_baseline_sets_round_trip_and_vmap_over_gains_without_retracing(name):
    p = presets.get(name)
    assert schema.to_dict(schema.from_dict(schema.to_dict(p))) == schema.to_dict(p)
    options = SimOptions(t1=0.5, integrator="rk4")  # the fixed-step program's cache
    sim.rollout(p, options)
    before = sim._rollout._cache_size()
    doubled = p.replace(gains={k: v * 1.1 for k, v in p.gains.items()}, x0=np.array([1.0, -1.0]))
    sim.rollout(doubled, options)
    assert sim._rollout._cache_size() == before  # other numbers, no new program

    def final(g):
        return sim.rollout(p.replace(gains=g), options).summary.final_abs[0]

    stacked = jax.tree_util.tree_map(lambda v: jnp.stack([v, 1.2 * v]), p.gains)
    batched = jax.vmap(final)(stacked)
    single = [final(jax.tree_util.tree_map(lambda v, i=i: v[i], stacked)) for i in range(2)]
    np.testing.assert_allclose(np.asarray(batched), np.asarray(single), rtol=1e-12)


@pytest.mark.parametrize("name", BASELINES)
def test_gradients_through_each_baseline_are_finite_even_from_rest(name):
    p = presets.get(name).replace(x0=np.zeros(2))  # sta: s = 0; pid: every term 0

    def cost(gains, x0):
        out = sim.rollout(p.replace(gains=gains, x0=x0), SimOptions(t1=0.3))
        return out.summary.effort + jnp.sum(out.summary.final_abs)

    grad = jax.jit(jax.grad(cost, argnums=(0, 1)))  # one compilation for both points
    g_gains, g_x0 = grad(p.gains, jnp.zeros(2))
    leaves = jax.tree_util.tree_leaves((g_gains, g_x0))
    assert all(bool(jnp.all(jnp.isfinite(v))) for v in leaves)
    g_far, _ = grad(p.gains, jnp.array([1.0, -0.5]))
    assert any(float(jnp.abs(v)) > 0 for v in jax.tree_util.tree_leaves(g_far))


def test_default_gains_place_the_poles_at_one_bandwidth():
    for n in (1, 2, 3):
        g = default_gains("pid", n, input_gain=2.0, w=3.0)
        keys = [k.key for k in get_controller("pid").gains(n)][:n]
        coefficients = [g["ki"]] + [g[k] for k in keys]  # s^0 .. s^n of the closed loop
        expected = np.poly(-3.0 * np.ones(n + 1))[::-1][:-1] / 2.0
        np.testing.assert_allclose(coefficients, expected)


def test_a_paper_set_converts_to_a_baseline_keeping_plant_constants_and_x0():
    raw = presets.as_dict("tuned-robust-arm") | {"x0": [0.3, -0.2]}
    d = converted(raw, "adrc", 1.0)
    assert d["plant"] == raw["plant"] and d["x0"] == raw["x0"]
    assert d["plant_constants"] == raw["plant_constants"] and "psi" not in d
    with pytest.raises(ParamError, match="start from a preset of the paper's law"):
        converted(d, "fixed-time", 1.0)


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"gains": {"kp": 1.0, "kd": 1.0, "ki": 1.0, "kx": 1.0}}, "unknown key(s) kx"),
        ({"gains": {"kp": 1.0, "ki": 1.0}}, "missing kd"),
        ({"gains": {"kp": -1.0, "kd": 1.0, "ki": 1.0}}, "gains.kp = -1.0 is out of range"),
        ({"gains": {"kp": 1.0, "kd": 1.0, "ki": 1.0, "kb": -0.5}}, "kb >= 0"),
        ({"psi": 0.1}, "unknown key(s): psi"),
        ({"gains": [1, 2]}, "gains: expected an object"),
        ({"controller": "lqr"}, "controller = 'lqr': must be one of"),
        ({"controller": "fixed-time"}, "gains: the fixed-time law has none"),
    ],
)
def test_bad_baseline_sets_name_the_key(change, needle):
    with pytest.raises(ParamError) as exc:
        schema.from_dict(presets.as_dict("pid") | change)
    assert needle in str(exc.value)


def test_cli_controller_switch_and_gain_override(tmp_path, capsys):
    out = tmp_path / "sim"
    argv = ["simulate", "--preset", "paper-case1-damped", "--controller", "pid"]
    assert main([*argv, "--set", "gains.kp=90", "--t1", "3", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["params"]["controller"] == "pid" and metrics["params"]["gains"]["kp"] == 90
    assert {"z", "x", "u"} <= set(np.load(out / "trajectory.npz").files)
    capsys.readouterr()
    assert main(
        ["simulate", "--preset", "pid", "--set", "gains.kq=1", "--out", str(tmp_path / "b")]
    )
    assert "gains: unknown key(s) kq" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_tuner_keys_follow_the_controller():
    pid = presets.get("pid")
    assert keys_for(pid, None) == ("kp", "kd", "ki")
    assert keys_for(presets.get("tuned-case1"), None) == DEFAULT_TUNE  # the eight
    with pytest.raises(Exception, match="not a key of the pid controller"):
        keys_for(pid, ("psi",))
    z = to_unconstrained(pid, ("kp", "kb"))  # kb = 0 starts from the floor, not log 0
    back = from_unconstrained(pid, z)
    assert float(back.gains["kp"]) == pytest.approx(75.0) and float(back.gains["kb"]) > 0
    assert TuneConfig().tune is None


def test_every_registered_controller_names_its_components():
    for name, c in CONTROLLERS.items():
        p = presets.get(name if name in BASELINES else "paper-case1")
        p = p if c.paper == get_controller(p.controller).paper else p
        if c.paper:
            p = p.replace(controller=name)
        y = c.initial_state(p, jnp.float64)
        assert len(c.component_names(p.n)) == c.component_magnitudes(y).shape[0]


@pytest.mark.parametrize("w_o", [25.0, 700.0, 3000.0])
def test_adrc_zero_order_hold_keeps_its_fixed_point_at_high_observer_bandwidth(w_o):
    """With y_1 = c and u = 0 held, zhat = (c, 0, .., 0) is the observer's equilibrium, so the
    exact one-period map must keep it: Ad zhat + Bd (0, c) = zhat. Computed in the raw
    coordinates the exponential of the non-normal [[M, G], [0, 0]] is NaN at w_o = 700 (an
    observer that diverges in its first period)."""
    from fxt_jax.model.baselines import eso_matrices, eso_zoh, zoh_matrices

    balanced = jax.jit(eso_zoh, static_argnums=0)  # op by op, expm alone compiled for 7 s
    for n in (1, 2, 3):
        ad, bd = (np.asarray(a) for a in balanced(n, jnp.float64(w_o), jnp.float64(1.3), 0.01))
        rest, scale = np.eye(n + 1)[0] * 0.7, w_o ** np.arange(n + 1)  # zhat_i ~ w_o^(i-1)
        miss = (ad @ rest + bd @ np.array([0.0, 0.7]) - rest) / scale
        assert np.max(np.abs(miss)) < 1e-12
        assert np.all(np.abs(np.linalg.eigvals(ad)) < 1)  # every pole at exp(-w_o Tc)
    if w_o >= 700:
        raw = jax.jit(lambda w: zoh_matrices(*eso_matrices(2, w, 1.3), 0.01))
        raw_ad, raw_bd = raw(jnp.float64(w_o))
        miss = np.asarray(raw_ad) @ np.eye(3)[0] + np.asarray(raw_bd)[:, 1] - np.eye(3)[0]
        # what the balance avoids: raw, the map misses its fixed point or is NaN altogether
        assert not np.all(np.abs(miss / w_o ** np.arange(3)) < 1e-6)
