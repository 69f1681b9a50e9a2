"""A rig's realities (docs/rig.md: delay, quantization, actuator lag) against the independent
reference in reference_rig.py, written from the brief and the documentation without reading
the library; then what is cheap to check without a simulation: validation, draws, the plan's
structure, the quantizer's derivative, the falsifier's search space."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_rig as ref

from fxt_jax.analysis.batch import run_batch
from fxt_jax.cli import main
from fxt_jax.errors import InputError
from fxt_jax.params import presets, schema
from fxt_jax.plants.registry import get_plant
from fxt_jax.search.knobs import as_fixed, knob_space
from fxt_jax.sim.engine import plan_for, rollout
from fxt_jax.sim.loop import initial_state
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.rig import quantized
from fxt_jax.sim.sampled_data import measured
from fxt_jax.sim.scenario import ScenarioSpec, World, draw, load_spec, noise_keys

ARM = get_plant("one-link-arm")
ENCODER = 2 * math.pi / 4096
T1, TC = 2.0, 0.01
OPTIONS = SimOptions(t1=T1)
#: one structure for every case (a register of one period, quantized, lagged): each case's
#: knobs are World values, and a delay of 0, steps of 0 and tau = 0 are exactly no knob
STRUCTURE = ScenarioSpec(
    "rig-test",
    {
        "u_max": 20.0,
        "control_period": TC,
        "noise": 1e-3,
        "delay": {"uniform": [0, 1]},
        "quantization": {"uniform": [1e-4, 1e-2]},
        "actuator_lag": {"uniform": [0.002, 0.01]},
    },
)
CASES = {  # (delay, quantization steps, actuator lag)
    "delay": (1, [0.0, 0.0], 0.0),
    "quantization": (0, [ENCODER, 1e-3], 0.0),
    "actuator_lag": (0, [0.0, 0.0], 0.006),
    "all three": (1, [ENCODER, 1e-3], 0.006),
}
LANES = [  # (case, x0): each knob alone from one state, all three from two
    ("delay", [1.2, -0.8]),
    ("quantization", [-1.5, 1.0]),
    ("actuator_lag", [1.2, -0.8]),
    ("all three", [1.2, -0.8]),
    ("all three", [-1.5, 1.0]),
]


def _lanes():
    """(case names, x0s, World per lane) of :data:`LANES`; lane i's noise key is sample i's
    of seed 7."""
    names = [name for name, _ in LANES]
    x0s = [x0 for _, x0 in LANES]
    rows = [CASES[name] for name in names]
    count = len(names)
    world = World(
        jnp.full((count,), 20.0),
        jnp.full((count, 2), 1e-3),
        noise_keys(7, np.arange(count)),
        delay=jnp.asarray([r[0] for r in rows], jnp.int32),
        quantization=jnp.asarray([r[1] for r in rows]),
        actuator_lag=jnp.asarray([r[2] for r in rows]),
    )
    return names, np.asarray(x0s), world


def _noise(p, world, i, periods):
    """The noise the library adds to lane i's samples 0..periods (zero state, same formula)."""
    lane = jax.tree_util.tree_map(lambda a: a[i], world)
    y = initial_state(p.replace(x0=np.zeros(p.n)), jnp.float64)
    return np.asarray(jax.vmap(lambda j: measured(y, lane, j).x)(jnp.arange(periods + 1)))


def _theirs(d, knobs, noise):
    delay, steps, lag = knobs
    if d["controller"] in ("pid", "adrc", "sta"):
        return ref.simulate_baseline(
            d, T1, OPTIONS.dt, TC, u_max=20.0, noise=noise, delay=delay,
            quantization=steps, actuator_lag=lag,
        )  # fmt: skip
    scenario = {"u_max": 20.0, "control_period": TC, "delay": delay, "quantization": steps}
    return ref.simulate_rig(d, None, scenario | {"actuator_lag": lag}, T1, OPTIONS.dt, noise)


@pytest.mark.parametrize(
    "preset,loops",
    [  # the error-controlled loop once (its rig code is the same for every controller)
        ("tuned-robust-arm-more-keys", ("rk4",)),
        ("tuned-pid-robust-arm", ("rk4", "adaptive")),
    ],
)
def test_each_knob_and_all_three_agree_with_the_independent_reference(preset, loops):
    """The sampled-data loops (RK4 steps; error-controlled steps) against the reference's
    per-period solve_ivp: statuses equal, settling times within one control period."""
    p = presets.get(preset)
    names, x0s, world = _lanes()
    runs = {
        "rk4": jax.vmap(
            lambda x0, w: rollout(p.replace(x0=x0), OPTIONS, scenario=STRUCTURE, world=w).summary
        )(jnp.asarray(x0s), world)
    }
    if "adaptive" in loops:
        adaptive = OPTIONS.replace(integrator="adaptive")
        runs["adaptive"] = run_batch(p, x0s, adaptive, scenario=STRUCTURE, worlds=world).summary
    periods = round(T1 / TC)
    d = schema.to_dict(p)
    for i, name in enumerate(names):
        noise = _noise(p, world, i, periods)
        theirs = _theirs(d | {"x0": list(x0s[i])}, CASES[name], noise)
        status, t_settle = ref.settling(theirs, T1)
        assert status == "settled", (name, x0s[i])  # so that the settling times are compared
        for loop, ours in runs.items():
            where = (name, x0s[i].tolist(), loop)
            assert Status(int(ours.status[i])).label == status, where
            assert abs(float(ours.settling_time[i]) - t_settle) <= TC + 1e-9, where
            # the effort and peak |u| are of the held command in both (docs/rig.md)
            assert float(ours.peak_u[i]) == pytest.approx(theirs["peak_u_held"], abs=0.05)
            assert float(ours.effort[i]) == pytest.approx(theirs["effort_held"][-1], rel=0.02)


def test_gradients_through_every_knob_are_finite_and_the_lag_has_one():
    """The tuner's and the falsifier's gradients: finite with all three knobs acting, the
    straight-through quantizer keeping the feedback's sensitivity to x0."""
    p = presets.get("tuned-pid-robust-arm")
    _, _, world = _lanes()
    w = jax.tree_util.tree_map(lambda a: a[-1], world)  # all three knobs

    def effort(x0, tau):
        opts = SimOptions(t1=0.5, dt=2e-3)
        q = p.replace(x0=x0)
        out = rollout(q, opts, scenario=STRUCTURE, world=w._replace(actuator_lag=tau))
        return out.summary.effort

    g_x0, g_tau = jax.grad(effort, argnums=(0, 1))(jnp.asarray([1.2, -0.8]), jnp.float64(0.006))
    assert np.all(np.isfinite(g_x0)) and np.all(np.asarray(g_x0) != 0.0)
    assert np.isfinite(float(g_tau)) and float(g_tau) != 0.0


def test_quantizer_value_is_exact_and_its_derivative_the_identity():
    v = jnp.asarray([0.0104, -0.0046, 0.7, 0.5e-3, 1.5e-3])
    q = jnp.asarray([1e-3, 1e-3, 0.0, 1e-3, 1e-3])
    y = np.asarray(jax.jit(quantized)(v, q))
    np.testing.assert_array_equal(y, ref.quantize(v, q))
    assert y[0] == 1e-3 * 10.0  # q round(v / q), not v + (y - v)
    jac = jax.jit(jax.jacobian(quantized, argnums=(0, 1)))(v, q)
    np.testing.assert_array_equal(np.asarray(jac[0]), np.eye(5))
    np.testing.assert_array_equal(np.asarray(jac[1]), np.zeros((5, 5)))


def test_knobs_at_their_defaults_change_nothing_and_the_rig_leaves_other_draws_alone():
    arm, rig = load_spec("robust-arm"), load_spec("robust-arm-rig")
    zeros = ScenarioSpec("zeros", {**arm.knobs, "delay": 0, "quantization": 0, "actuator_lag": 0})
    zeros.check(ARM, 1e-3, 10.0)
    for integrator in ("rk4", "adaptive"):  # the same static structure: the same program
        opts = SimOptions(t1=10.0, integrator=integrator)
        assert plan_for(opts, zeros) == plan_for(opts, arm) != plan_for(opts, rig)
    rig.check(ARM, 1e-3, 10.0)
    plan = plan_for(SimOptions(t1=10.0, integrator="rk4"), rig)
    assert (plan.delay_slots, plan.quantized, plan.lagged, plan.substeps) == (1, True, True, 10)
    nominal = presets.get("tuned-robust-arm").plant_constants
    a, b = (draw(s, ARM, nominal, 500, seed=4) for s in (arm, rig))
    for name in a["constants"]:  # the rig's knobs draw from a stream of their own
        np.testing.assert_array_equal(a["constants"][name], b["constants"][name])
    assert set(b["factors"]) == set(a["factors"]) | {"actuator_lag"}  # failure_by_knob's
    lag = b["actuator_lag"]
    assert 0.002 <= lag.min() and lag.max() <= 0.010 and lag.std() > 0.002
    np.testing.assert_array_equal(b["delay"], 1)
    np.testing.assert_array_equal(b["quantization"], np.tile([ENCODER, 0.0], (500, 1)))
    drawn = ScenarioSpec("d", {"control_period": TC, "delay": {"uniform": [0, 2]}})
    assert np.array_equal(np.unique(draw(drawn, ARM, nominal, 300, 1)["delay"]), [0, 1, 2])


@pytest.mark.parametrize(
    "knobs,needle",
    [
        ({"delay": 1}, "needs sampled-data control"),
        ({"quantization": [1e-3, 0]}, "needs sampled-data control"),
        ({"actuator_lag": 0.01}, "needs sampled-data control"),
        ({"control_period": TC, "delay": 1.5}, "whole number of control periods"),
        ({"control_period": TC, "delay": -1}, "[0, 1000]"),
        ({"control_period": TC, "delay": 1e12}, "[0, 1000]"),
        ({"control_period": TC, "delay": 1000}, "shorter than the horizon"),
        ({"control_period": TC, "delay": {"log_uniform": [1, 2]}}, "uniform over whole"),
        ({"control_period": TC, "delay": {"uniform": [0, 1.5]}}, "whole number"),
        ({"control_period": TC, "quantization": -1e-3}, "0 (none) or in [1e-12, 1000]"),
        ({"control_period": TC, "quantization": [1e-3, 0, 0]}, "one per state (2)"),
        ({"control_period": TC, "quantization": float("nan")}, "finite"),
        ({"control_period": TC, "quantization": {"uniform": [0, 1e-3]}}, "a range must lie"),
        ({"control_period": TC, "actuator_lag": float("inf")}, "finite"),
        ({"control_period": TC, "actuator_lag": 1e-9}, "[1e-06, 1000] s"),
        ({"control_period": TC, "actuator_lag": 5e3}, "[1e-06, 1000] s"),
        ({"control_period": TC, "actuator_lag": {"scale": [1, 2]}}, "uniform | log_uniform"),
    ],
)
def test_bad_rig_knobs_are_refused_naming_the_knob_and_its_range(knobs, needle):
    with pytest.raises(InputError) as info:
        ScenarioSpec("bad", knobs).check(ARM, 1e-3, 2.0)
    assert needle in str(info.value)
    assert info.value.field.split(".")[1] in {"delay", "quantization", "actuator_lag"}


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--delay", "2"], "--delay 2: needs sampled-data control"),
        (["--control-period", "0.01", "--delay", "0.5"], "--delay 0.5: must be a whole"),
        (["--control-period", "0.01", "--quantization", "1e-3,x"], "--quantization 1e-3,x"),
        (["--control-period", "0.01", "--actuator-lag", "-1"], "--actuator-lag -1"),
    ],
)
def test_bad_rig_flags_are_one_line_naming_the_flag(tmp_path, capsys, argv, needle):
    out = tmp_path / "o"
    rc = main(["simulate", "--preset", "pid", *argv, "--t1", "0.5", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1 and not out.exists()


def test_a_scenario_file_knob_is_named_by_file_and_key(tmp_path, capsys):
    f = tmp_path / "rig.json"
    f.write_text(json.dumps({"control_period": 0.01, "actuator_lag": {"uniform": [0, 0.01]}}))
    rc = main(["simulate", "--preset", "pid", "--scenario", str(f), "--out", str(tmp_path / "o")])
    assert rc == 2 and f'{f}: key "actuator_lag"' in capsys.readouterr().err


def test_the_falsifier_searches_the_drawn_rig_knobs_under_the_draws_names():
    knobs = {
        **load_spec("robust-arm-rig").knobs,
        "delay": {"uniform": [0, 2]},
        "quantization": [{"log_uniform": [1e-4, 1e-2]}, 0.0],
    }
    spec = ScenarioSpec("search", knobs)
    p = presets.get("tuned-robust-arm")
    names, lo, hi, to_world = knob_space(spec, ARM, p.plant_constants)
    values = draw(spec, ARM, p.plant_constants, 8, seed=2)
    assert {"delay", "quantization_1", "actuator_lag"} <= set(names) <= set(values["factors"])
    point = {"delay": 1.6, "quantization_1": 2e-3, "actuator_lag": 0.004}
    row = np.array([point.get(k, 0.5 * (a + b)) for k, a, b in zip(names, lo, hi)])
    _, u_max, rig = to_world(jnp.asarray(row))
    assert float(u_max) == 20.0 and int(rig["delay"]) == 2
    np.testing.assert_allclose(np.asarray(rig["quantization"]), [2e-3, 0.0])
    assert float(rig["actuator_lag"]) == pytest.approx(0.004)
    fixed = as_fixed(spec, {**point, "delay": 2.0})
    fixed.check(ARM, 1e-3, 10.0)
    assert fixed.knobs["quantization"] == [2e-3, 0.0] and fixed.knobs["delay"] == 2.0
    assert fixed.knobs["actuator_lag"] == 0.004 and fixed.delay_slots == 2
