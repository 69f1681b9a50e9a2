"""The falsifier and the region search: budgets, projections, exact re-scoring against the
independent reference, the CLI and its bad input."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
import reference

from fxt_jax.analysis.batch import run_batch
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states
from fxt_jax.cli import main
from fxt_jax.errors import InputError
from fxt_jax.params import presets, schema
from fxt_jax.search.falsify import FalsifyConfig, describe, exact_score, falsify
from fxt_jax.search.geometry import project
from fxt_jax.search.region import region
from fxt_jax.sim.engine import rollout
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.scenario import ScenarioSpec

TUNED = presets.get("tuned-case1")


def test_projections_land_in_the_region():
    x = jnp.array([[5.0, -0.1], [0.0, 0.0], [0.3, 0.4]])
    np.testing.assert_allclose(
        project(x, Sampling("box", 1.0)), [[1.0, -0.1], [0.0, 0.0], [0.3, 0.4]]
    )
    shell = np.asarray(project(x, Sampling("ball", 2.0, 1.0)))
    np.testing.assert_allclose(np.linalg.norm(shell, axis=1), [2.0, 1.0, 1.0])
    np.testing.assert_allclose(shell[2], [0.6, 0.8])  # radial: the direction is kept


def test_exact_score_ranks_divergence_above_any_settling_time():
    S, N, D = Status.SETTLED, Status.NOT_SETTLED, Status.DIVERGED
    s = exact_score(
        np.array([S, N, D, D]),
        np.array([3.0, 10.0, 10.0, 10.0]),
        np.array([np.inf, np.inf, 0.5, 2.0]),
        10.0,
    )
    np.testing.assert_allclose(s, [3.0, 10.0, 19.5, 18.0])


def test_falsifier_beats_its_random_phase_and_its_worst_case_is_real():
    t1 = 3.0
    cfg = FalsifyConfig(
        region=Sampling("box", 3.0), budget=160, starts=4, options=SimOptions(t1=t1)
    )
    out = falsify(TUNED, cfg)
    assert out.evaluations <= cfg.budget and len(out.history) == cfg.ascent_steps
    w, random_phase, baseline = out.worst, out.random_phase, out.random_baseline
    assert np.all(np.abs(w["x0"]) <= 3.0 + 1e-12) and baseline["evaluations"] == cfg.budget
    # the worst settling time over a 31 x 31 grid of the box, on the falsifier's own RK4 (auto
    # would take adaptive steps for a batch this size): the random phase alone (40 states)
    # does not reach it, so the ascent has something to find
    assert out.integrator["integrator"] == "rk4"
    grid = sample_initial_states(Sampling("grid", 3.0, per_axis=31), 2, 0, 0)
    g = run_batch(TUNED, grid, SimOptions(t1=t1, integrator="rk4")).summary
    grid_worst = float(np.max(exact_score(g.status, g.settling_time, g.t_fail, t1)))
    assert random_phase["score"] < grid_worst - 0.05
    # the ascent climbs above its random phase to the grid's worst (within a step), and
    # beats plain random sampling at the same budget
    assert w["score"] > random_phase["score"] + 0.05
    assert w["score"] >= grid_worst - 2e-3
    assert w["score"] > baseline["score"]
    best = [h["best_score"] for h in out.history]
    assert best == sorted(best) and best[-1] == w["score"]
    # the reported worst x0, re-simulated independently, settles when and as reported
    d = schema.to_dict(TUNED)
    ref = reference.simulate(
        {**d, "x0": w["x0"]}, d["plant_constants"], t1, 1e-3, rtol=1e-9, atol=1e-10
    )
    status, t_settle = reference.settling(ref, t1)
    assert status == w["status"] == Status.SETTLED.label
    assert abs(t_settle - w["settling_time"]) <= 2e-3
    assert describe(w) == f"settled at {w['settling_time']:.3f} s"


def test_with_adaptive_steps_each_ascent_step_is_rescored_by_the_adaptive_solver():
    t1 = 3.0
    # the previous test's search, so the RK4 run reuses its compiled programs
    fixed = FalsifyConfig(budget=160, starts=4, options=SimOptions(t1=t1))
    adaptive = fixed.options.replace(integrator="adaptive")
    cfg = FalsifyConfig(budget=160, starts=4, options=adaptive)
    out, ref = falsify(TUNED, cfg, baseline=False), falsify(TUNED, fixed, baseline=False)
    assert out.rescored == cfg.ascent_steps and ref.rescored == 0  # each step's worst
    assert out.evaluations == ref.evaluations  # the re-scoring is outside the budget
    w = out.worst  # its score is the adaptive solver's own, re-run alone (to the tolerance:
    # in another batch position rounding can move an accept or reject decision)
    one = run_batch(TUNED, np.asarray([w["x0"]]), adaptive).summary
    assert w["settling_time"] == pytest.approx(float(one.settling_time[0]), abs=1e-6)
    # the same ascent path (RK4 gradients), scored by a more accurate solver: within 2 ms
    assert abs(w["score"] - ref.worst["score"]) <= 2e-3


def test_with_adaptive_steps_a_sampled_scenario_is_rescored_in_its_own_world():
    """Limit, control period, noise: the re-scored worst point meets the world its ascent
    gave it, so its score is the RK4 ascent's to the fixed grid's dt."""
    spec = ScenarioSpec("sampled", {"u_max": 20.0, "control_period": 0.01, "noise": 1e-3})
    fixed = FalsifyConfig(budget=64, starts=4, options=SimOptions(t1=3.0))
    cfg = FalsifyConfig(budget=64, starts=4, options=fixed.options.replace(integrator="adaptive"))
    out = falsify(TUNED, cfg, spec, baseline=False)
    ref = falsify(TUNED, fixed, spec, baseline=False)
    assert out.rescored == cfg.ascent_steps
    for a, r in zip(out.history, ref.history):
        assert abs(a["batch_worst"] - r["batch_worst"]) <= 1e-3 + 1e-6


def test_region_brackets_the_failure_radius_and_its_counterexample_fails():
    paper = presets.get("paper-case1-damped")
    cfg = FalsifyConfig(budget=64, starts=4, options=SimOptions(t1=5.0))
    out = region(paper, cfg, r_max=3.0, tol=0.1)
    assert out.counterexample is not None and out.radius < out.counterexample_norm <= 3.0
    assert out.counterexample_norm - out.radius <= 0.1 + 1e-9
    assert out.counterexample_norm == pytest.approx(np.linalg.norm(out.counterexample["x0"]))
    assert out.evaluations == sum(
        cfg.budget - (cfg.budget - cfg.random_budget) % (2 * cfg.starts) for _ in out.searches
    )
    d = schema.to_dict(paper)
    ref = reference.simulate({**d, "x0": out.counterexample["x0"]}, d["plant_constants"], 5.0, 1e-3)
    assert reference.settling(ref, 5.0)[0] != Status.SETTLED.label
    assert "no counterexample in" in out.statement
    # what the searches ran on is stored, as falsify.json and summary.json store it
    assert out.integrator["requested"] == "auto" and out.to_dict()["integrator"]["reason"]


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"budget": 8, "starts": 16}, "Falsify.budget"),
        ({"starts": 0}, "Falsify.starts"),
        ({"random_fraction": 1.0}, "Falsify.random_fraction"),
        ({"region": Sampling("grid", 1.0, per_axis=3)}, "Falsify.region"),
    ],
)
def test_bad_falsifier_settings_are_refused(kwargs, field):
    with pytest.raises(InputError) as exc:
        FalsifyConfig(**kwargs)
    assert exc.value.field == field


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["falsify", "--box", "0"], "--box"),
        (["falsify", "--ball", "3,1"], "--ball"),
        (["falsify", "--budget", "4", "--starts", "16"], "--budget"),
        (["region", "--r-max", "-1"], "--r-max"),
    ],
)
def test_cli_bad_input(tmp_path, capsys, argv, needle):
    out = tmp_path / "o"
    rc = main([*argv, "--preset", "tuned-case1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1 and not out.exists()


def test_cli_falsify_writes_json_and_figure(tmp_path, capsys):
    out = tmp_path / "f"
    argv = ["falsify", "--preset", "tuned-case1", "--box", "2", "--t1", "2"]
    assert main([*argv, "--budget", "48", "--starts", "4", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    d = json.loads((out / "falsify.json").read_text())
    w = d["worst"]
    assert f"worst: {describe(w)}" in stdout and (out / "falsify.png").exists()
    assert d["evaluations"] <= 48 and np.all(np.abs(w["x0"]) <= 2.0 + 1e-12)
    assert d["random_baseline"]["evaluations"] == 48
    # the worst case written is what a fresh rollout of its x0 gives on the integrator stored
    ran = d["integrator"]
    assert ran["requested"] == "auto" and ran["integrator"] == "rk4"  # a small batch
    r = rollout(TUNED.replace(x0=np.asarray(w["x0"])), SimOptions(t1=2.0, integrator="rk4"))
    r = r.summary
    assert Status(int(r.status)).label == w["status"]
    assert float(r.settling_time) == pytest.approx(w["settling_time"], abs=1e-12)


def test_cli_compare_puts_sets_side_by_side_on_the_same_states(tmp_path, capsys):
    out = tmp_path / "c"
    assert (
        main(
            [
                "compare",
                "tuned-case1",
                "paper-case1-damped",
                "--n",
                "12",
                "--t1",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    rows = (out / "compare.csv").read_text().strip().splitlines()
    assert rows[0].startswith("set,settled,diverged") and len(rows) == 3
    d = json.loads((out / "compare.json").read_text())
    assert d["rows"]["tuned-case1"]["settled"] >= d["rows"]["paper-case1-damped"]["settled"]
    assert d["rows"]["tuned-case1"]["count"] == d["rows"]["paper-case1-damped"]["count"] == 12
    # every sample is counted once, and the table holds the numbers of the JSON
    for label, row in d["rows"].items():
        assert row["settled"] + row["not_settled"] + row["diverged"] == row["count"], label
    for line in rows[1:]:
        label, settled, diverged = line.split(",")[:3]
        assert (int(settled), int(diverged)) == (
            d["rows"][label]["settled"],
            d["rows"][label]["diverged"],
        )
    assert main(["compare", "tuned-case1", "nope", "--out", str(tmp_path / "x")]) == 2
    assert (
        main(["compare", "tuned-case1", "chain3", "--out", str(tmp_path / "y")]) == 2
    )  # orders differ


def test_adversarial_states_climb_and_stay_in_the_box(monkeypatch):
    import jax

    import tuning.tuner as tuner
    from fxt_jax.sim.options import SimOptions as Opt
    from tuning.objective import Objective, per_sample
    from tuning.space import from_unconstrained
    from tuning.tuner import TuneConfig, tune

    base, r1, k = presets.get("paper-case1-damped"), 1.5, 3
    cfg = TuneConfig(
        sampling=Sampling("box", r1),
        n=4,
        steps=3,
        holdout_n=4,
        holdout=Opt(t1=2.0),
        objective=Objective(sim=Opt(t1=1.0, dt=2e-3)),
        adversarial=k,
        patience=10,
        population=0,
    )
    # record each step's parameters and batch, and each ascent of the adversarial states
    steps, ascents = [], []
    real_programs, real_ascend = tuner.step_programs, tuner._ascend_states

    def recording_programs(*a, **kw):
        f, apply = real_programs(*a, **kw)

        def g(z, x0s, world, start_set):
            steps.append((jax.tree_util.tree_map(np.asarray, z), np.asarray(x0s)))
            return f(z, x0s, world, start_set)

        return g, apply

    def recording_ascend(states, grad_x, sampling):
        moved = real_ascend(states, grad_x, sampling)
        ascents.append((np.array(states), np.array(moved)))
        return moved

    monkeypatch.setattr(tuner, "step_programs", recording_programs)
    monkeypatch.setattr(tuner, "_ascend_states", recording_ascend)
    out = tune(base, cfg, progress=lambda s: None)
    assert len(out.history) == 3 and len(steps) == len(ascents) == 3
    cost = jax.jit(lambda p, x0s: per_sample(p, x0s, cfg.objective)[0])
    for j, ((z, batch), (before, after)) in enumerate(zip(steps, ascents)):
        # the batch trains on the adversarial states, and their ascent stays in the box
        np.testing.assert_array_equal(batch[-k:], before)
        assert np.all(np.abs(after) <= r1 + 1e-12) and not np.array_equal(after, before)
        if j + 1 < len(ascents):
            np.testing.assert_array_equal(ascents[j + 1][0], after)
        # each ascent raises every adversarial state's cost under that step's parameters
        p = from_unconstrained(base, {name: jnp.asarray(v) for name, v in z.items()})
        assert np.all(np.asarray(cost(p, after)) > np.asarray(cost(p, before))), j
    # and over the steps, at the starting parameters, the states climb
    chain = [ascents[0][0], *(after for _, after in ascents)]
    climb = [float(np.sum(cost(base, x))) for x in chain]
    assert climb == sorted(climb) and climb[-1] > climb[0], climb
    with pytest.raises(InputError, match="adversarial"):
        TuneConfig(sampling=Sampling("file", path="x.csv"), adversarial=2)


def test_tune_horizon_follows_the_controller(capsys):
    from fxt_jax.cli import build_parser
    from tuning.command import config_of

    args = build_parser().parse_args(["tune", "--controller", "finite-time"])
    assert config_of(args, 1e-3, None, "finite-time").objective.sim.t1 == 10.0
    args = build_parser().parse_args(["tune"])
    assert config_of(args, 1e-3, None, "fixed-time").objective.sim.t1 == 4.0
    args = build_parser().parse_args(["tune", "--t1", "6", "--controller", "finite-time"])
    assert config_of(args, 1e-3, None, "finite-time").objective.sim.t1 == 6.0
