"""The tuner: reparameterisation, surrogate vs exact, finite gradients, resume, CLI."""

import csv
import functools
import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fxt_jax.analysis.batch import run_batch
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states
from fxt_jax.cli import main
from fxt_jax.errors import InputError
from fxt_jax.params import presets, schema
from fxt_jax.params.files import load_json
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.scenario import load_spec
from tuning.gradient import gradient_mode, value_and_forward_grad
from tuning.objective import Objective, aggregate, loss, per_sample
from tuning.space import (
    DEFAULT_TUNE,
    PAPER_TUNE,
    TUNABLE,
    check_names,
    from_unconstrained,
    to_unconstrained,
)
from tuning.tuner import TuneConfig, _batch, exact_metrics, tune

BASE = presets.get("paper-case1-damped")
SMALL = Objective(sim=SimOptions(t1=1.0, dt=2e-3))


def test_reparameterisation_round_trip_and_constraints():
    p = BASE.replace(beta=np.float64(1.3))
    z = to_unconstrained(p, TUNABLE)
    q = from_unconstrained(p, {k: jnp.asarray(v) for k, v in z.items()})
    for k in TUNABLE:
        if k == "observer_damping" or k == "gamma" or k == "delta":
            np.testing.assert_allclose(
                np.asarray(getattr(q, k)), np.maximum(np.asarray(getattr(p, k)), 1e-3), rtol=1e-12
            )
        else:
            np.testing.assert_allclose(
                np.asarray(getattr(q, k)), np.asarray(getattr(p, k)), rtol=1e-12
            )
    schema.from_dict(schema.to_dict(q))  # still a valid parameter set
    for big in (-50.0, 50.0):  # sigmoid(+-50) is exactly 1 or 0 in float64: z is clipped first
        z_big = {k: jnp.full(np.shape(v), big) for k, v in z.items()}
        r = from_unconstrained(p, z_big)
        schema.from_dict(schema.to_dict(r))  # every extreme is a valid parameter set
        assert -1 / 2 < float(r.b) < 0 and float(r.beta) > 1
    with pytest.raises(ValueError, match="choose from"):
        check_names(["psi", "zeta"])
    with pytest.raises(ValueError, match="psi named twice"):
        check_names(["psi", "psi"])
    assert check_names(["paper"]) == ("psi", "ell", "b", "delta")  # a name for a list
    assert check_names(["paper", "kappa"]) == ("psi", "ell", "b", "delta", "kappa")
    # the paper's laws tune eight keys unless told otherwise; a baseline all its gains but kb
    assert TuneConfig().resolved(p).tune == DEFAULT_TUNE and len(DEFAULT_TUNE) == 8
    assert TuneConfig().resolved(presets.get("pid")).tune == ("kp", "kd", "ki")
    # the auto effort weight: the paper's laws' nominal and ranged ones, a baseline's in any world
    ranged = TuneConfig(scenario=load_spec("robust-arm"))
    weights = [
        cfg.resolved(presets.get(name)).objective.effort_weight
        for cfg in (TuneConfig(), ranged)
        for name in ("paper-case1-damped", "pid")
    ]
    assert weights == [1e-2, 1e-3, 6e-3, 1e-3]


def test_observer_damping_follows_delta_at_the_starting_ratio():
    z = {"delta": jnp.log(jnp.array([8.0, 0.5]))}
    q = from_unconstrained(BASE, z)
    zeta = lambda p: np.asarray(p.observer_damping) / (2 * np.sqrt(np.asarray(p.delta)))  # noqa: E731
    np.testing.assert_allclose(
        zeta(q), zeta(BASE), rtol=1e-12
    )  # critical (1) for the damped preset
    np.testing.assert_allclose(np.asarray(q.observer_damping), 2 * np.sqrt([8.0, 0.5]), rtol=1e-12)
    free = from_unconstrained(BASE, z, keep_damping_ratio=False)
    np.testing.assert_array_equal(
        np.asarray(free.observer_damping), np.asarray(BASE.observer_damping)
    )
    paper = presets.get("paper-case1")  # the printed, undamped observer stays undamped
    assert np.all(np.asarray(from_unconstrained(paper, z).observer_damping) == 0)
    both = from_unconstrained(BASE, z | {"observer_damping": jnp.log(jnp.array([1.0, 1.0]))})
    np.testing.assert_allclose(
        np.asarray(both.observer_damping), [1.0, 1.0], rtol=1e-12
    )  # tuned: its own value


def test_soft_settling_tracks_exact_settling_at_the_shipped_band():
    assert Objective().soft.band == 0.03  # what the tuner ships with, and what is checked here
    x0s = jnp.array([[0.5, -1.5], [-0.4, 0.9], [1.0, 0.0], [-1.2, 2.0]])
    obj = Objective(sim=SimOptions(t1=6.0, dt=1e-3))
    costs, summary, soft = per_sample(BASE, x0s, obj)
    assert np.all(np.asarray(summary.status) == Status.SETTLED)
    np.testing.assert_allclose(
        np.asarray(soft.last_outside) + obj.sim.dt, np.asarray(summary.settling_time), atol=0.1
    )
    assert np.all(np.abs(np.asarray(soft.alive_time) - 6.0) < 0.01)
    # the cost is the surrogate plus the weighted effort plus the (here ~0) blow-up penalty
    # plus the weighted mean log-distance to the band (the blow-up level's after a divergence)
    far = np.log1p(obj.soft.alive_level / obj.sim.eps)
    alive = np.asarray(soft.alive_time)
    expected = (
        np.asarray(soft.last_outside)
        + obj.sim.dt
        + obj.w_effort * np.asarray(summary.effort)
        + (6.0 - alive)
        + obj.distance_weight * (np.asarray(soft.distance) + (6.0 - alive) * far) / 6.0
    )
    # the distance is the integral of log(1 + max_i |x_i| / eps): positive, below its bound
    assert np.all(np.asarray(soft.distance) > 0)
    assert np.all(np.asarray(soft.distance) < 6.0 * np.log1p(2.0 / obj.sim.eps))
    np.testing.assert_allclose(np.asarray(costs), expected, rtol=1e-12)


def test_aggregates():
    c = jnp.array([1.0, 2.0, 3.0, 10.0])
    assert float(aggregate(c, Objective(aggregate="mean"))) == pytest.approx(4.0)
    soft = float(aggregate(c, Objective(aggregate="softmax", temperature=0.5)))
    assert soft == pytest.approx(
        0.5 * (np.log(np.sum(np.exp(np.asarray(c) / 0.5))) - np.log(4.0)), rel=1e-12
    )
    assert 9.0 < soft < 10.0  # close to the worst sample, below it
    assert float(aggregate(c, Objective(aggregate="cvar", cvar_alpha=0.25))) == pytest.approx(10.0)


@functools.lru_cache(maxsize=1)
def _both_gradients():
    """Reverse and forward mode of the tuner's loss, each compiled once for a batch of three
    states (both cases of the test below run on it)."""

    def f(z, x0s):
        return loss(z, BASE, x0s, SMALL)

    return (
        jax.jit(jax.value_and_grad(f, has_aux=True)),
        jax.jit(value_and_forward_grad(f)),
    )


@pytest.mark.parametrize(
    "x0s,z",
    [
        # a diverging sample (in ~20 ms), a plain one and the origin (sig's derivative
        # convention at 0)
        ([[2.5, 2.5], [0.5, -1.5], [0.0, 0.0]], None),
        # regression: this sample blows up at t = 0.018 s; without clipping the RK4 stage
        # inputs, the discarded step's intermediates overflowed and d loss / d ell was
        # 0 * inf = NaN (with two plain states beside it: one batch shape, one compilation)
        (
            [[2.7586708156255764, 1.5495781036179146], [0.5, -1.5], [0.0, 0.0]],
            {
                "b": 0.2376820738257888,
                "delta": [0.643149935192055, 0.7431469748243194],
                "ell": -0.7431471800231355,
                "psi": -2.822588580879477,
            },
        ),
    ],
)
def test_forward_mode_gradient_equals_reverse_mode(x0s, z):
    """Both modes give one finite loss and gradient where the first sample diverges."""
    x0s = jnp.asarray(x0s)
    z = to_unconstrained(BASE, ("psi", "ell", "b", "delta")) if z is None else z
    z = {k: jnp.asarray(v, jnp.float64) for k, v in z.items()}
    reverse, forward = _both_gradients()
    (v_r, (s_r, _)), g_r = reverse(z, x0s)
    (v_f, (s_f, _)), g_f = forward(z, x0s)
    assert int(s_r.status[0]) == Status.DIVERGED and np.isfinite(float(v_r))
    assert any(float(jnp.abs(v).sum()) > 0 for v in g_r.values())
    assert float(v_f) == pytest.approx(float(v_r), rel=1e-12)
    np.testing.assert_array_equal(np.asarray(s_f.status), np.asarray(s_r.status))
    for k in z:
        assert np.all(np.isfinite(np.asarray(g_f[k])))
        np.testing.assert_allclose(np.asarray(g_f[k]), np.asarray(g_r[k]), rtol=1e-8, atol=1e-10)


def test_gradient_mode_resolution_and_refusal():
    few = {"psi": np.zeros(()), "delta": np.zeros(2)}
    many = {"theta": np.zeros(17)}
    assert gradient_mode(TuneConfig(), few) == "forward"
    assert gradient_mode(TuneConfig(), many) == "reverse"
    assert gradient_mode(TuneConfig(adversarial=2), few) == "reverse"
    assert gradient_mode(TuneConfig(gradient="reverse"), few) == "reverse"
    with pytest.raises(InputError, match="TuneConfig.gradient"):
        TuneConfig(gradient="sideways")
    with pytest.raises(InputError, match="adversarial states need"):
        TuneConfig(gradient="forward", adversarial=2)


CFG = TuneConfig(
    tune=PAPER_TUNE,  # the four of the paper: the tests' runs stay as small as they were
    sampling=Sampling("box", 1.5),
    n=4,
    steps=4,
    holdout_n=6,
    holdout=SimOptions(t1=2.0),
    objective=SMALL,
    patience=100,
    population=0,  # gradient descent from the start itself (tests/test_tuning_global.py)
)


TWO_DEVICES = """
import json, jax
jax.config.update("jax_enable_x64", True)
from test_tuning import BASE, CFG
from tuning.tuner import tune
assert len(jax.devices()) == 2
compiles, marks = [], []
def on_event(name, secs, **kw):
    if name.endswith("backend_compile_duration"):
        compiles.append(name)
jax.monitoring.register_event_duration_secs_listener(on_event)
progress = lambda line: marks.append(len(compiles)) if line.startswith("step") else None
out = tune(BASE, CFG.replace(steps=3), progress=progress)
# programs compiled after the first step's line and before the last one's: none
tuned = {k: getattr(out.params, k).tolist() for k in ("psi", "ell", "b", "delta")}
print(json.dumps({"history": out.history, "mode": out.gradient_mode, "params": tuned,
                  "later_compiles": marks[-1] - marks[0]}))
"""


def test_tune_takes_the_same_steps_on_two_devices_and_in_reverse_mode_and_traces_once():
    """The batch split over two host devices in forward mode (a new Python), and one device
    in reverse mode (here): the same steps to the modes' rounding."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(__file__), env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", TWO_DEVICES], capture_output=True, text=True, env=env, timeout=600
    )
    assert done.returncode == 0, done.stderr
    two = json.loads(done.stdout.strip().splitlines()[-1])
    one = tune(BASE, CFG.replace(steps=3, gradient="reverse"), progress=lambda s: None)
    assert (two["mode"], one.gradient_mode) == ("forward", "reverse")
    for key in ("loss", "grad_norm"):
        np.testing.assert_allclose(
            [h[key] for h in two["history"]], [h[key] for h in one.history], rtol=1e-8
        )
    for k, v in two["params"].items():
        np.testing.assert_allclose(v, np.asarray(getattr(one.params, k)), rtol=1e-8)
    # z and the optimiser state keep one placement: the gradient is traced once, not per step
    assert two["later_compiles"] == 0  # steps 2 and 3 reuse step 1's programs


def test_resume_continues_where_it_stopped(tmp_path):
    straight = tune(BASE, CFG, progress=lambda s: None)
    ckpt = str(tmp_path / "run.ckpt.npz")
    tune(BASE, CFG.replace(steps=2), checkpoint_path=ckpt, progress=lambda s: None)
    resumed = tune(BASE, CFG, checkpoint_path=ckpt, resume=True, progress=lambda s: None)
    assert [h["step"] for h in resumed.history] == [0, 1, 2, 3]
    np.testing.assert_allclose(
        [h["loss"] for h in resumed.history],
        [h["loss"] for h in straight.history],
        rtol=1e-10,
    )
    for k in ("psi", "ell", "b", "delta"):
        np.testing.assert_allclose(
            np.asarray(getattr(resumed.params, k)),
            np.asarray(getattr(straight.params, k)),
            rtol=1e-10,
        )
    # the held-out metrics are those of the kept parameters on the held-out states
    after = exact_metrics(run_batch(straight.params, straight.holdout, CFG.holdout))
    assert straight.after == after and straight.after["count"] == 6
    assert straight.before == exact_metrics(run_batch(BASE, straight.holdout, CFG.holdout))


def test_cli_tune_writes_a_parameter_set_simulate_accepts(tmp_path, capsys):
    out = tmp_path / "t.json"
    argv = [
        "tune",
        "--tune",
        "paper",
        "--box",
        "1.5",
        "--n",
        "4",
        "--steps",
        "2",
        "--t1",
        "1",
        "--holdout-n",
        "4",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    assert "step    1/2" in stdout and "before:" in stdout and "after:" in stdout
    d = json.loads(out.read_text())
    prov = d["provenance"]
    assert prov["start"] == "preset paper-case1-damped" and prov["config"]["tune"] == [
        "psi",
        "ell",
        "b",
        "delta",
    ]
    assert {"jax", "optax", "numpy"} <= set(prov["versions"]) and prov["holdout_after"][
        "count"
    ] == 4
    # only the tuned keys may differ from the start
    start = presets.as_dict("paper-case1-damped")
    assert all(d[k] == start[k] for k in ("mu", "beta", "gamma", "x0", "chi_hat0"))
    # the held-out numbers in the provenance are those of the set written, on the held-out
    # states it names
    tuned, _ = load_json(out)
    held = prov["holdout"]
    x0s = sample_initial_states(Sampling("box", 1.5), 2, held["count"], held["seed"])
    res = run_batch(tuned, x0s, SimOptions(t1=held["t1"], dt=held["dt"]))
    assert exact_metrics(res) == prov["holdout_after"]
    history = json.loads((tmp_path / "t.history.json").read_text())
    assert [h["step"] for h in history] == [0, 1] and prov["steps_run"] == 2
    assert (tmp_path / "t.history.json").exists() and (tmp_path / "t.png").exists()
    assert not (tmp_path / "t.json.ckpt.npz").exists()
    assert (
        main(["simulate", "--params", str(out), "--t1", "1", "--out", str(tmp_path / "sim")]) == 0
    )
    capsys.readouterr()
    # an existing file is not overwritten without --force
    before = out.read_text()
    assert main(argv) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == before


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--tune", "psi,zeta"], "--tune psi,zeta: zeta: choose from paper, default, all"),
        (["--tune", "paper,psi"], "--tune paper,psi: psi named twice (a named set included)"),
        (["--n", "0"], "--n"),
        (["--lr", "-1"], "--lr"),
        (["--sweep", "a,b"], "--sweep"),
        (["--x0-file", "/none.csv"], "cannot read"),
        (["--dt", "0.3"], "does not divide"),
        (["--preset", "pid", "--tune", "paper"], "--tune paper: psi, ell, b, delta are not keys"),
        (["--x0-file", "BIG"], "row 2 lies beyond the blow-up level 1e+06"),
        (["--x0-file", "BIG", "--fixed-batch"], "--fixed-batch with --x0-file: a no-op"),
        (["--no-curriculum"], "--no-curriculum: a no-op (this run is one stage"),
        (["--preset", "paper-case1", "--free-damping"], "observer is undamped"),
        # the larger share of the batch is blamed, before the run's first line
        (["--adversarial", "100000", "--n", "4"], "--adversarial 100000: would need about"),
    ],
)
def test_cli_tune_bad_input(tmp_path, capsys, argv, message):
    (tmp_path / "big.csv").write_text("0.5,0\n1e7,0\n")
    argv = [str(tmp_path / "big.csv") if a == "BIG" else a for a in argv]
    out = tmp_path / "new" / "never.json"
    assert main(["tune", *argv, "--steps", "1", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert message in captured.err and captured.err.count("\n") == 1, captured.err
    assert not (tmp_path / "new").exists() and not captured.out  # no folder, no work begun


def test_a_checkpoint_of_another_run_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    """A corrupt checkpoint, one of more steps than asked for, and one that the other kind of
    run (one stage, or a curriculum in stages) left: each refused before the global phase
    or the first step, and the output it would replace is kept."""
    from tuning import checkpoint, command, global_phase
    from tuning.gradient import optimiser

    def no_work(*args, **kwargs):
        raise AssertionError("the work began")

    monkeypatch.setattr(global_phase, "search", no_work)
    cfg = CFG.replace(population=4, steps=2)
    ckpt = str(tmp_path / "run.ckpt.npz")
    pathlib.Path(ckpt).write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="cannot be read as a tuner checkpoint"):
        tune(BASE, cfg, checkpoint_path=ckpt, resume=True, progress=lambda s: None)
    resolved = cfg.resolved(BASE)
    z = {k: jnp.asarray(v) for k, v in to_unconstrained(BASE, resolved.tune).items()}
    state = optimiser(resolved.clip, resolved.lr).init(z)
    history = [{"step": k} for k in range(3)]
    best = {"loss": 1.0, "step": 0, "z": z}
    checkpoint.save(ckpt, checkpoint.fingerprint(BASE, resolved), 3, z, state, history, best, 0)
    with pytest.raises(InputError, match="must be >= the 3 steps") as exc:
        tune(BASE, cfg, checkpoint_path=ckpt, resume=True, progress=lambda s: None)
    assert exc.value.field == "TuneConfig.steps"
    # the command line: a single stage's checkpoint for a run in stages, and the reverse
    monkeypatch.setattr(command, "tune_each", no_work)
    out = tmp_path / "t.json"
    out.write_text("{}")
    for left, flags in ((".ckpt.npz", ["--scenario", "robust-arm"]), (".ckpt.npz.stage1", [])):
        pathlib.Path(f"{out}{left}").write_bytes(b"x")
        argv = ["tune", "--preset", "pid", *flags, "--resume", "--out", str(out)]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "--resume:" in err and "start afresh" in err and out.read_text() == "{}", err
        os.unlink(f"{out}{left}")


def test_tune_runs_with_worst_case_aggregates():
    """CVaR (the default under a ranged scenario) through the whole loop; softmax is the same
    loop with another aggregate, whose value test_aggregates checks."""
    cfg = CFG.replace(steps=2, objective=SMALL.replace(aggregate="cvar"))
    out = tune(BASE, cfg, progress=lambda s: None)
    losses = [h["loss"] for h in out.history]
    assert len(losses) == 2 and all(np.isfinite(losses))
    # the aggregate is above the mean of the per-sample costs (CVaR > mean) on the
    # same first batch, and it is the aggregate of that batch's costs
    mean_cfg = cfg.replace(objective=SMALL)
    mean_loss = tune(BASE, mean_cfg.replace(steps=1), progress=lambda s: None).history[0]["loss"]
    assert losses[0] > mean_loss + 1e-9
    costs = per_sample(BASE, jnp.asarray(_batch(cfg, BASE.n, 0)), cfg.objective)[0]
    assert float(np.mean(costs)) == pytest.approx(mean_loss, rel=1e-10)
    assert float(aggregate(costs, cfg.objective)) == pytest.approx(losses[0], rel=1e-10)


def test_resume_with_patience_equals_an_uninterrupted_run(tmp_path):
    cfg = CFG.replace(steps=10, patience=2)
    straight = tune(BASE, cfg, progress=lambda s: None)
    assert len(straight.history) < 10  # early stop happened
    ckpt = str(tmp_path / "p.ckpt.npz")
    # stopped one step before the early stop, with the no-improvement counter at 1: a resume
    # that forgot the counter would run longer than the uninterrupted run
    tune(
        BASE,
        cfg.replace(steps=len(straight.history) - 1),
        checkpoint_path=ckpt,
        progress=lambda s: None,
    )
    # a checkpoint of another configuration is refused, not silently loaded
    with pytest.raises(ValueError, match=r"another run \(config.lr 0.05 -> 0.01\)"):
        tune(BASE, cfg.replace(lr=0.01), checkpoint_path=ckpt, resume=True, progress=lambda s: None)
    resumed = tune(BASE, cfg, checkpoint_path=ckpt, resume=True, progress=lambda s: None)
    assert [h["loss"] for h in resumed.history] == pytest.approx(
        [h["loss"] for h in straight.history], rel=1e-10
    )
    assert len(resumed.history) == len(straight.history)


def test_truncated_checkpoint_is_refused(tmp_path):
    ckpt = tmp_path / "t.ckpt.npz"
    tune(BASE, CFG.replace(steps=1), checkpoint_path=str(ckpt), progress=lambda s: None)
    ckpt.write_bytes(ckpt.read_bytes()[:100])
    with pytest.raises(ValueError, match="cannot be read"):
        tune(BASE, CFG, checkpoint_path=str(ckpt), resume=True, progress=lambda s: None)


TINY = ["--tune", "paper", "--box", "1.5", "--n", "4", "--t1", "1", "--holdout-n", "4"]
TINY += ["--population", "0"]


def test_cli_sweep_writes_one_set_per_weight_and_the_front(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["tune", *TINY, "--steps", "1", "--sweep", "1e-3,1e-2", "--out", str(out)]) == 0
    capsys.readouterr()
    assert (tmp_path / "s_w0.001.json").exists() and (tmp_path / "s_w0.01.json").exists()
    rows = (tmp_path / "s_front.csv").read_text().strip().splitlines()
    assert (
        rows[0].startswith("effort_weight,")
        and len(rows) == 3
        and (tmp_path / "s_front.png").exists()
    )
    w = [
        json.loads((tmp_path / f).read_text())["provenance"]["config"]["objective"]["effort_weight"]
        for f in ("s_w0.001.json", "s_w0.01.json")
    ]
    assert w == [1e-3, 1e-2]
    # each row of the front is the held-out result of the set it names, trained at its weight
    for row in csv.DictReader(rows):
        prov = json.loads(pathlib.Path(row["file"]).read_text())["provenance"]
        assert float(row["effort_weight"]) == prov["config"]["objective"]["effort_weight"]
        after = prov["holdout_after"]
        assert (int(row["settled"]), int(row["count"])) == (after["settled"], after["count"])
        assert float(row["median_effort"]) == pytest.approx(after["median_effort"], rel=1e-12)


def test_cli_resume_continues_an_interrupted_run(tmp_path, capsys, monkeypatch):
    import tuning.tuner as tuner

    out = tmp_path / "r.json"
    argv = ["tune", *TINY, "--steps", "3", "--out", str(out)]
    calls = {"n": 0}
    real = tuner._save_checkpoint

    def interrupt_after_two(*a, **k):
        real(*a, **k)
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(tuner, "_save_checkpoint", interrupt_after_two)
    assert main(argv) == 130
    assert (
        "--resume" in capsys.readouterr().out
        and (tmp_path / "r.json.ckpt.npz").exists()
        and not out.exists()
    )
    monkeypatch.setattr(tuner, "_save_checkpoint", real)
    assert main(argv + ["--resume"]) == 0
    assert "resumed from" in capsys.readouterr().out
    history = json.loads((tmp_path / "r.history.json").read_text())
    assert [h["step"] for h in history] == [0, 1, 2] and not (tmp_path / "r.json.ckpt.npz").exists()


# a start that settles nothing, in training or held out (chain3 without its step gains), and
# no global phase to find it a better one: the tuned set is rejected (also test_reliability.py)
TUNE_FAILS = [
    "tune",
    "--tune",
    "paper",
    "--preset",
    "chain3",
    "--set",
    "kappa=1,1,1",
    "--set",
    "ell=0.5",
    "--box",
    "0.5",
    "--n",
    "2",
    "--steps",
    "1",
    "--t1",
    "0.5",
    "--holdout-n",
    "3",
    "--population",
    "0",
    "--selection",  # a phase of its own elsewhere: not what these runs are about
    "0",
]


def test_cli_tune_never_presents_a_failure_as_a_result(tmp_path, capsys):
    """chain3 without its step gains (kappa = 1, ell = 0.5: the paper's gains) settles
    nothing, in training or held out: the tuned set is rejected, exit 1; --force means
    replace files, accepting a rejected set is its own flag."""
    out = tmp_path / "c.json"
    argv = [*TUNE_FAILS, "--out", str(out)]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert (
        "settles none" in captured.err
        and captured.err.count("\n") == 1
        and "Tried: 1 gradient steps" in captured.err
        and "docs/tuning.md" in captured.err
    )
    assert not out.exists() and (tmp_path / "c.rejected.json").exists()
    # --force only replaces files: the rejected set still is not the result, and a good set
    # already at --out is left as it was (data loss)
    out.write_text('{"a good set": true}\n')
    assert main(argv + ["--force"]) == 1 and out.read_text() == '{"a good set": true}\n'
    assert capsys.readouterr().err.count("\n") == 1
    # --accept-rejected writes it as the result, with a warning
    with pytest.warns(UserWarning, match="settles none.*--accept-rejected"):
        assert main(argv + ["--force", "--accept-rejected"]) == 0
    written = json.loads(out.read_text(), parse_constant=pytest.fail)  # no NaN, no Infinity
    assert "a good set" not in written and written["provenance"]["steps_run"] == 1


def test_cli_holdout_integrator_runs_the_check_on_adaptive_steps(tmp_path, capsys):
    out = tmp_path / "a.json"
    argv = ["tune", *TINY, "--steps", "1", "--selection", "0", "--out", str(out)]
    assert main([*argv, "--holdout-integrator", "adaptive"]) == 0
    assert "integrator: adaptive (dopri5, rtol 1e-07, atol 1e-07" in capsys.readouterr().out
    prov = json.loads(out.read_text())["provenance"]
    assert prov["config"]["holdout"]["integrator"] == "adaptive"
    ran = prov["holdout"]["integrator"]  # what ran, per run of the check, as summary.json's
    assert ran["after"]["integrator"] == "adaptive" and ran["before"]["requested"] == "adaptive"
    assert prov["holdout_after"]["count"] == 4
    # refused before any work where adaptive steps do not apply, naming the flag
    assert main([*argv, "--force", "--holdout-integrator", "adaptive", "--noise", "1e-3"]) == 2
    assert "--holdout-integrator adaptive: noise without a control" in capsys.readouterr().err
