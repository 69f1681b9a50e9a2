"""Scenarios (docs/scenarios.md) against the independent reference in reference_scenarios.py:
saturation with anti-windup, sampled-data control, noise, perturbed constants."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_scenarios as ref

from fxt_jax.analysis.batch import run_batch
from fxt_jax.cli import main
from fxt_jax.params import presets, schema
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim.engine import rollout
from fxt_jax.sim.loop import initial_state
from fxt_jax.sim.metrics import Status, summary_to_dict
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.sampled_data import measured
from fxt_jax.sim.scenario import ScenarioSpec, draw, fixed, load_spec, worlds

P = presets.get("paper-case1-damped")
ARM = get_plant("one-link-arm")


def _noise_rows(world, n_periods, n):
    """The noise our loop adds in periods 0..n_periods (the same formula, a zero state)."""
    y = initial_state(P.replace(x0=np.zeros(n)), jnp.float64)
    return np.stack([np.asarray(measured(y, world, j).x) for j in range(n_periods + 1)])


def _case(rng):
    """A scenario drawn here (never seen while writing the library): fixed knob values."""
    knobs = {
        "m": rng.uniform(0.7, 1.3),
        "L": rng.uniform(0.7, 1.3),
        "M": rng.uniform(0.7, 1.3),
        "disturbance_scale": rng.uniform(0, 3),
        "d2_omega": float(np.exp(rng.uniform(np.log(0.01), np.log(2)))),
    }
    kind = rng.integers(4)
    if kind in (1, 3):
        knobs["u_max"] = rng.uniform(2.0, 8.0)
        knobs["anti_windup"] = bool(rng.integers(2))
    if kind in (2, 3):
        knobs["control_period"] = [0.002, 0.005, 0.01][rng.integers(3)]
        knobs["noise"] = [0.0, 1e-3][rng.integers(2)]
    x0 = rng.uniform(-1.5, 1.5, 2)
    return knobs, x0


@pytest.mark.parametrize("seed", [11, 12, 13, 14, 15, 16])
def test_scenario_semantics_agree_with_the_independent_reference(seed):
    rng = np.random.default_rng(seed)
    knobs, x0 = _case(rng)
    spec = ScenarioSpec("case", knobs)
    spec.check(ARM, 1e-3)
    p = P.replace(x0=x0)
    q, world = fixed(spec, p, seed=seed)
    options = SimOptions(t1=8.0, dt=1e-3)
    ours = rollout(q, options, scenario=spec, world=world, save=True)
    s = summary_to_dict(ours.summary)
    d = schema.to_dict(p)
    nominal = dict(d["plant_constants"]) | {k: knobs[k] for k in ("m", "L", "M", "d2_omega")}
    scenario = {
        "u_max": knobs.get("u_max"),
        "anti_windup": knobs.get("anti_windup", True),
        "control_period": knobs.get("control_period"),
        "disturbance_scale": knobs["disturbance_scale"],
    }
    m = spec.substeps(1e-3)
    noise = _noise_rows(world, options.n_steps // m, 2) if m else None
    theirs = ref.simulate_scenario(d, nominal, scenario, options.t1, options.dt, noise)
    status, t_settle = ref.settling(theirs, options.t1)
    assert s["status"] == status, (knobs, s, status)
    period = knobs.get("control_period", 1e-3)
    if status == "settled":
        assert abs(s["settling_time"] - t_settle) <= period + 1e-3 + 1e-9, (
            s["settling_time"],
            t_settle,
        )
    if "u_max" in knobs:
        assert s["peak_u"] <= knobs["u_max"] + 1e-12
        assert s["saturation_fraction"] == pytest.approx(theirs["saturation_fraction"], abs=0.02)
    k = min(len(theirs["t"]), 3001)
    np.testing.assert_allclose(np.asarray(ours.trajectory.x)[:k], theirs["x"][:k], atol=2e-3)


def test_an_actuator_limit_that_never_binds_changes_nothing_beyond_rounding():
    # on the fixed step (adaptive steps feed the ulps back into the step size: 3e-14 here)
    options = SimOptions(t1=5.0, integrator="rk4")
    nominal = rollout(P, options, save=True)
    spec = ScenarioSpec("loose", {"u_max": 1e9})
    q, world = fixed(spec, P)
    loose = rollout(q, options, scenario=spec, world=world, save=True)
    # the weight w = 1 enters as a product, which XLA may fuse differently: ulps, not more
    np.testing.assert_allclose(
        np.asarray(loose.trajectory.x), np.asarray(nominal.trajectory.x), rtol=1e-12, atol=1e-15
    )
    assert float(loose.summary.saturation_fraction) == 0.0
    assert float(loose.summary.settling_time) == float(nominal.summary.settling_time)


def test_noise_is_reproducible_and_independent_of_chunking():
    spec = ScenarioSpec(
        "noisy", {"noise": 5e-3, "control_period": 0.005, "m": {"scale": [0.8, 1.2]}}
    )
    x0s = np.random.default_rng(3).uniform(-1, 1, (9, 2))
    values = draw(spec, ARM, P.plant_constants, 9, seed=4)
    kw = {
        "plant_values": values["constants"],
        "scenario": spec,
        "worlds": worlds(values, 4, "float64"),
    }
    a = run_batch(P, x0s, SimOptions(t1=2.0), chunk=16, **kw)
    b = run_batch(P, x0s, SimOptions(t1=2.0), chunk=4, segment=100, **kw)
    for key in ("status", "settling_time", "t_fail"):
        np.testing.assert_array_equal(getattr(a.summary, key), getattr(b.summary, key))
    np.testing.assert_allclose(a.summary.effort, b.summary.effort, rtol=1e-12)
    other = draw(spec, ARM, P.plant_constants, 9, seed=5)
    c = run_batch(
        P,
        x0s,
        SimOptions(t1=2.0),
        chunk=16,
        plant_values=other["constants"],
        scenario=spec,
        worlds=worlds(other, 5, "float64"),
    )
    assert not np.allclose(a.summary.effort, c.summary.effort)


def test_robust_arm_draws_respect_their_ranges():
    spec = load_spec("robust-arm")
    values = draw(spec, ARM, P.plant_constants, 2000, seed=0)
    c, f = values["constants"], values["factors"]
    assert np.all((c["m"] >= 0.7) & (c["m"] <= 1.3)) and np.all(values["u_max"] == 20.0)
    np.testing.assert_allclose(c["d2_amp"], f["disturbance_scale"])
    np.testing.assert_allclose(c["d1_amp"], 0.1 * f["disturbance_scale"])
    assert 0.01 <= c["d2_omega"].min() and c["d2_omega"].max() <= 2.0
    assert (
        abs(np.median(np.log(c["d2_omega"])) - 0.5 * (np.log(0.01) + np.log(2))) < 0.2
    )  # log-uniform
    assert spec.substeps(1e-3) == 10 and np.all(values["noise"] == 1e-3)


def test_gradients_through_a_saturated_sampled_loop_are_finite():
    spec = ScenarioSpec("hard", {"u_max": 2.0, "control_period": 0.004, "noise": 1e-3})
    q, world = fixed(spec, P)
    g = jax.grad(
        lambda psi: (
            rollout(
                q.replace(psi=psi), SimOptions(t1=1.0, dt=2e-3), scenario=spec, world=world
            ).summary.effort
        )
    )(jnp.float64(0.0625))
    assert np.isfinite(float(g)) and float(g) != 0.0


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--scenario", "nowhere"], "--scenario"),
        (["--control-period", "0.0015"], "multiple of dt"),
        (["--noise", "-1"], "sigma"),
        (["--noise", "1,2,3"], "per state"),
        (["--u-max", "0"], "--u-max"),
    ],
)
def test_bad_scenario_input_is_one_line_and_writes_nothing(tmp_path, capsys, argv, needle):
    out = tmp_path / "o"
    rc = main(["simulate", "--preset", "paper-case1", *argv, "--t1", "0.5", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1 and not out.exists()


@pytest.mark.parametrize(
    "content,needle",
    [
        ({"m": {"uniform": [2, 1]}}, "lo <= hi"),
        ({"zeta": 1}, "not a knob of plant"),
        ({"d2_omega": {"log_uniform": [0, 1]}}, "lo > 0"),
        ({"m": {"normal": [0, 1]}}, "expected a number"),
    ],
)
def test_bad_scenario_files_are_refused(tmp_path, capsys, content, needle):
    f = tmp_path / "s.json"
    f.write_text(json.dumps(content))
    out = tmp_path / "o"
    rc = main(
        [
            "montecarlo",
            "--preset",
            "paper-case1",
            "--scenario",
            str(f),
            "--n",
            "4",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and not out.exists()


def test_cli_montecarlo_under_a_scenario_breaks_failures_down_by_knob(tmp_path, capsys):
    out = tmp_path / "mc"
    assert (
        main(
            [
                "montecarlo",
                "--preset",
                "tuned-case1",
                "--scenario",
                "robust-arm",
                "--box",
                "3",
                "--n",
                "24",
                "--t1",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"]["name"] == "robust-arm"
    knobs = summary["fixed-time"]["failure_by_knob"]
    assert set(knobs) == {"m", "L", "M", "disturbance_scale", "d2_omega"}
    assert all(sum(q["count"] for q in v["quarters"]) == 24 for v in knobs.values())
    data = np.load(out / "samples.npz")
    assert data["knob_d2_omega"].shape == (24,) and (out / "failure_by_knob.png").exists()
    assert set(np.unique(data["status"])) <= {s.label for s in Status}
    # every knob's quarters split the same failures that samples.npz records, and each
    # quarter holds the samples whose drawn value lies in it
    n_failed = int(np.sum(data["status"] != Status.SETTLED.label))
    assert summary["fixed-time"]["counts"]["settled"] == 24 - n_failed
    for knob, v in knobs.items():
        assert sum(q["failed"] for q in v["quarters"]) == n_failed, knob
        values = data[f"knob_{knob}"]
        lo, hi = v["quarters"][0]["lo"], v["quarters"][-1]["hi"]
        assert lo == pytest.approx(values.min()) and hi == pytest.approx(values.max()), knob
