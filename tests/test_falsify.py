"""The falsifier and the region search: budgets, projections, exact re-scoring against the
independent reference, the CLI and its bad input."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
import reference

from fxt_jax.analysis.initial_states import Sampling
from fxt_jax.cli import main
from fxt_jax.errors import InputError
from fxt_jax.params import presets, schema
from fxt_jax.search.falsify import FalsifyConfig, exact_score, falsify, project
from fxt_jax.search.region import region
from fxt_jax.sim.options import SimOptions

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
    s = exact_score(
        np.array([0, 1, 2, 2]),
        np.array([3.0, 10.0, 10.0, 10.0]),
        np.array([np.inf, np.inf, 0.5, 2.0]),
        10.0,
    )
    np.testing.assert_allclose(s, [3.0, 10.0, 19.5, 18.0])


def test_falsifier_beats_its_random_phase_and_its_worst_case_is_real():
    cfg = FalsifyConfig(
        region=Sampling("box", 3.0), budget=160, starts=4, options=SimOptions(t1=3.0)
    )
    out = falsify(TUNED, cfg)
    assert out["evaluations"] <= cfg.budget and len(out["history"]) == cfg.ascent_steps
    w = out["worst"]
    assert w["score"] >= out["random_phase"]["score"] and np.all(np.abs(w["x0"]) <= 3.0 + 1e-12)
    assert out["random_baseline"]["evaluations"] == cfg.budget
    # the reported worst x0, re-simulated independently, settles when and as reported
    d = schema.to_dict(TUNED)
    ref = reference.simulate(
        {**d, "x0": w["x0"]}, d["plant_constants"], 3.0, 1e-3, rtol=1e-9, atol=1e-10
    )
    status, t_settle = reference.settling(ref, 3.0)
    assert status == w["status"]
    if status == "settled":
        assert abs(t_settle - w["settling_time"]) <= 2e-3


def test_region_brackets_the_failure_radius_and_its_counterexample_fails():
    paper = presets.get("paper-case1-damped")
    cfg = FalsifyConfig(budget=64, starts=4, options=SimOptions(t1=5.0))
    out = region(paper, cfg, r_max=3.0, tol=0.1)
    assert out["counterexample"] is not None and out["radius"] < out["counterexample_norm"] <= 3.0
    assert out["counterexample_norm"] - out["radius"] <= 0.1 + 1e-9
    assert out["evaluations"] == sum(
        cfg.budget - (cfg.budget - cfg.random_budget) % (2 * cfg.starts) for _ in out["searches"]
    )
    d = schema.to_dict(paper)
    ref = reference.simulate(
        {**d, "x0": out["counterexample"]["x0"]}, d["plant_constants"], 5.0, 1e-3
    )
    assert reference.settling(ref, 5.0)[0] != "settled"
    assert "no counterexample in" in out["statement"]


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
    assert (
        main(
            [
                "falsify",
                "--preset",
                "tuned-case1",
                "--box",
                "2",
                "--t1",
                "2",
                "--budget",
                "48",
                "--starts",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "worst:" in capsys.readouterr().out
    d = json.loads((out / "falsify.json").read_text())
    assert {"worst", "evaluations", "random_baseline", "history", "config"} <= set(d)
    assert (
        set(d["worst"]) >= {"x0", "scenario", "status", "settling_time"}
        and (out / "falsify.png").exists()
    )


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
    assert main(["compare", "tuned-case1", "nope", "--out", str(tmp_path / "x")]) == 2
    assert (
        main(["compare", "tuned-case1", "chain3", "--out", str(tmp_path / "y")]) == 2
    )  # orders differ


def test_adversarial_states_climb_and_stay_in_the_box():
    from fxt_jax.sim.options import SimOptions as Opt
    from tuning.objective import Objective
    from tuning.tuner import TuneConfig, tune

    cfg = TuneConfig(
        sampling=Sampling("box", 1.5),
        n=4,
        steps=3,
        holdout_n=4,
        holdout=Opt(t1=2.0),
        objective=Objective(sim=Opt(t1=1.0, dt=2e-3)),
        adversarial=3,
        patience=10,
    )
    out = tune(presets.get("paper-case1-damped"), cfg, progress=lambda s: None)
    assert out["config"]["adversarial"] == 3 and len(out["history"]) == 3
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
