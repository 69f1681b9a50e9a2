"""Monte-Carlo: sampling, statuses against the reference, chunk/device invariance, verdict, CLI."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import reference

from fxt_jax.analysis.batch import run_batch
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states
from fxt_jax.analysis.montecarlo import montecarlo
from fxt_jax.analysis.verdict import statistics, verdict
from fxt_jax.cli import main
from fxt_jax.params import presets, schema
from fxt_jax.sim.metrics import STATUS_NAMES, Status, Summary
from fxt_jax.sim.options import SimOptions

P = presets.get("paper-case1-damped")


def test_samplers_shapes_ranges_and_reproducibility(tmp_path):
    box = sample_initial_states(Sampling("box", 2.0), 2, 500, 3)
    assert box.shape == (500, 2) and np.abs(box).max() <= 2.0
    np.testing.assert_array_equal(box, sample_initial_states(Sampling("box", 2.0), 2, 500, 3))
    assert not np.array_equal(box, sample_initial_states(Sampling("box", 2.0), 2, 500, 4))
    shell = sample_initial_states(Sampling("ball", 3.0, 1.0), 3, 2000, 0)
    norms = np.linalg.norm(shell, axis=1)
    assert norms.min() >= 1.0 - 1e-12 and norms.max() <= 3.0 + 1e-12
    # uniform in volume: P(||x|| <= 2) = (8 - 1) / (27 - 1)
    assert abs(np.mean(norms <= 2.0) - 7 / 26) < 0.04
    grid = sample_initial_states(Sampling("grid", 1.0, per_axis=5), 2, 0, 0)
    assert grid.shape == (25, 2) and set(np.unique(grid)) == {-1.0, -0.5, 0.0, 0.5, 1.0}
    csv = tmp_path / "x0.csv"
    csv.write_text("# x1, x2\n0.1, 0.2\n-0.3, 0.4\n")
    np.testing.assert_array_equal(
        sample_initial_states(Sampling("file", path=str(csv)), 2, 0, 0), [[0.1, 0.2], [-0.3, 0.4]]
    )
    npy = tmp_path / "x0.npy"
    np.save(npy, np.ones((3, 2)))
    assert sample_initial_states(Sampling("file", path=str(npy)), 2, 0, 0).shape == (3, 2)
    with pytest.raises(ValueError, match="expected rows of 3"):
        sample_initial_states(Sampling("file", path=str(csv)), 3, 0, 0)


def test_statuses_and_settling_times_agree_with_independent_reference():
    """Initial states drawn here at random, never looked at while writing the library."""
    x0s = sample_initial_states(Sampling("box", 3.0), 2, 6, seed=2024)
    res = run_batch(P, x0s, SimOptions(t1=10.0, dt=1e-3))
    d = schema.to_dict(P)
    statuses = []
    for i, x0 in enumerate(x0s):
        ref = reference.simulate(
            {**d, "x0": list(x0)}, d["plant_constants"], 10.0, 1e-3, rtol=1e-9, atol=1e-10
        )
        status, t_settle = reference.settling(ref, 10.0)
        statuses.append(status)
        assert STATUS_NAMES[res.summary.status[i]] == status, f"x0 = {x0}"
        if status == "settled":
            assert abs(res.summary.settling_time[i] - t_settle) <= 2e-3 + 1e-12
        if status == "diverged":
            assert abs(res.summary.t_fail[i] - ref["diverged_at"]) < 2e-3
    assert {"settled", "diverged"} <= set(statuses)  # the draw exercises both outcomes


def test_results_do_not_depend_on_chunk_size():
    x0s = sample_initial_states(Sampling("box", 2.5), 2, 37, seed=5)
    a = run_batch(P, x0s, SimOptions(t1=3.0), chunk=64)
    b = run_batch(P, x0s, SimOptions(t1=3.0), chunk=8)
    np.testing.assert_array_equal(a.summary.status, b.summary.status)
    for key in ("settling_time", "effort", "peak_u", "t_fail", "final_abs"):
        np.testing.assert_allclose(
            getattr(a.summary, key), getattr(b.summary, key), rtol=1e-12, atol=0
        )


def test_segments_drop_diverged_samples_without_changing_any_result():
    from fxt_jax.analysis.batch import segments

    assert segments(10, 4) == [(0, 4), (4, 4), (8, 2)] and segments(5, 50) == [(0, 5)]
    x0s = sample_initial_states(Sampling("box", 3.0), 2, 24, seed=8)
    one = run_batch(P, x0s, SimOptions(t1=2.0), segment=2000)  # one uninterrupted scan
    many = run_batch(
        P, x0s, SimOptions(t1=2.0), segment=170, chunk=8
    )  # 12 segments, the last shorter
    diverged = one.summary.status == Status.DIVERGED
    assert diverged.any() and not diverged.all()
    for key in ("status", "settling_time", "t_fail", "runaway"):  # decisions: exactly the same
        np.testing.assert_array_equal(getattr(one.summary, key), getattr(many.summary, key))
    for key in (
        "effort",
        "peak_u",
        "final_abs",
        "tail_max",
    ):  # a sample's vector lane may move: rounding
        np.testing.assert_allclose(
            getattr(one.summary, key), getattr(many.summary, key), rtol=1e-12, atol=0
        )
    # a diverged sample costs at most the segment it failed in
    failed_step = np.where(
        diverged, np.rint(np.where(diverged, one.summary.t_fail, 0) / 1e-3), 0
    )  # t_fail = (k + 1) dt
    cost = np.where(diverged, np.ceil(failed_step / 170) * 170, 2000).astype(int)
    assert many.steps_simulated == np.minimum(cost, 2000).sum() < one.steps_simulated == 24 * 2000


def test_two_forced_host_devices_equal_one_device(tmp_path):
    script = textwrap.dedent("""
        import json, sys
        import jax
        jax.config.update("jax_enable_x64", True)
        import numpy as np
        from fxt_jax.params import presets
        from fxt_jax.analysis.batch import run_batch
        from fxt_jax.sim.options import SimOptions
        from fxt_jax.analysis.initial_states import Sampling, sample_initial_states
        assert len(jax.devices()) == 2, jax.devices()
        p = presets.get("paper-case1-damped")
        x0s = sample_initial_states(Sampling("box", 2.5), 2, 21, seed=9)
        two = run_batch(p, x0s, SimOptions(t1=3.0), chunk=8)
        one = run_batch(p, x0s, SimOptions(t1=3.0), chunk=8, devices=jax.devices()[:1])
        keys = ("status", "settling_time", "effort", "peak_u", "t_fail", "final_abs")
        pair = lambda k: [np.asarray(getattr(r.summary, k)).tolist() for r in (two, one)]
        json.dump({"devices": list(two.devices), **{k: pair(k) for k in keys}}, sys.stdout)
    """)
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
        "JAX_PLATFORMS": "cpu",
    }
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["devices"]) == 2
    for key in ("status", "settling_time", "effort", "peak_u", "t_fail", "final_abs"):
        two, one = out[key]
        np.testing.assert_allclose(
            np.asarray(two, float), np.asarray(one, float), rtol=1e-12, atol=0, err_msg=key
        )


def test_statistics_and_verdict_use_only_settled_samples():
    S, N, D = Status.SETTLED, Status.NOT_SETTLED, Status.DIVERGED
    res = Summary(
        status=np.array([S, S, D, N, S]),
        settling_time=np.array([1.0, 2.0, 10.0, 10.0, 3.0]),
        effort=np.array([1.0, 2.0, 1e9, 5.0, 3.0]),
        peak_u=np.ones(5),
        final_abs=np.zeros((5, 2)),
        tail_max=np.zeros((5, 2)),
        t_fail=np.array([np.inf, np.inf, 0.1, np.inf, np.inf]),
        runaway=np.array([-1, -1, 2, -1, -1]),
        saturation_fraction=np.zeros(5),
        chattering=np.zeros(5),
    )
    s = statistics(res)
    assert s["counts"] == {"settled": 3, "not_settled": 1, "diverged": 1}
    assert (
        s["settling_time"]["max"] == 3.0
        and s["effort"]["max"] == 3.0
        and s["runaway"] == {"chi_hat": 1}
    )
    x0s = np.array([[0.1, 0], [0.5, 0], [3.0, 0], [2.0, 0], [1.0, 0]])
    v = verdict(x0s, res, n_bins=3)
    assert v["kind"] == "not stable beyond a radius" and v["failure_radius"] == 2.0
    flat = res._replace(
        status=np.full(5, Status.SETTLED),
        settling_time=np.array([3.0, 3.1, 3.05, 2.9, 3.0]),
    )
    assert verdict(x0s, flat, n_bins=3)["kind"] == "bounded and flat"
    grow = flat._replace(settling_time=np.array([1.0, 1.2, 6.0, 4.0, 2.0]))
    assert verdict(x0s, grow, n_bins=3)["kind"] == "growing"
    # nothing diverged, some still outside the band at t1: the horizon was short, not unstable
    short = res._replace(status=np.array([S, S, N, N, S]), t_fail=np.full(5, np.inf))
    v = verdict(x0s, short, n_bins=3)
    assert v["kind"] == "not settled within the horizon" and "not stable" not in v["text"]
    assert v["failure_radius"] == 2.0 and "none diverged" in v["text"]


def test_plant_factors_change_results_and_are_validated():
    x0s = np.array([[0.5, -1.5]] * 3)
    res = run_batch(P, x0s, SimOptions(t1=2.0), plant_values={"m": np.array([0.8, 1.0, 1.2])})
    assert len(set(np.round(res.summary.effort, 9))) == 3
    with pytest.raises(ValueError, match="plant_values"):
        run_batch(P, x0s, SimOptions(t1=2.0), plant_values={"q": np.ones(3)})


def test_library_call_with_finite_time_comparison():
    out = montecarlo(
        P, Sampling("box", 0.5), count=8, options=SimOptions(t1=5.0), compare_finite_time=True
    )
    assert out.controllers == ["fixed-time", "finite-time"]
    assert out.x0.shape == (8, 2) and np.all(np.abs(out.x0) <= 0.5)
    fixed, finite = (out.runs[c].result.summary for c in out.controllers)
    assert np.all(fixed.status == Status.SETTLED)
    # the summary counts what the per-sample results say
    for c in out.controllers:
        status = out.runs[c].result.summary.status
        counts = {s.label: int(np.sum(status == s)) for s in Status}
        assert out.runs[c].summary["counts"] == counts
    assert out.runs["fixed-time"].summary["counts"]["settled"] == 8
    # the second run is the other controller on the same states, not a copy of the first
    assert not np.allclose(finite.effort, fixed.effort, rtol=1e-6)
    assert out.theory["T"] is None and out.theory["failing"]


def test_cli_montecarlo_writes_samples_summary_and_figures(tmp_path, capsys):
    out = tmp_path / "mc"
    rc = main(
        [
            "montecarlo",
            "--preset",
            "paper-case1-damped",
            "--grid",
            "2.5,4",
            "--t1",
            "3",
            "--compare-finite-time",
            "--chunk",
            "8",
            "--out",
            str(out),
        ]
    )
    stdout = capsys.readouterr().out
    assert rc == 0 and "verdict" in stdout and "samples" in stdout
    data = np.load(out / "samples.npz")
    assert data["x0"].shape == (16, 2) and set(data["status"]) <= set(STATUS_NAMES)
    assert {"settling_time", "effort", "finite_time_status"} <= set(data.files)
    summary = json.loads((out / "summary.json").read_text())
    # summary.json counts what samples.npz holds, sample by sample, for both controllers
    for label, key in (("fixed-time", "status"), ("finite-time", "finite_time_status")):
        statuses = list(data[key])
        assert summary[label]["counts"] == {s: statuses.count(s) for s in STATUS_NAMES}
    assert "verdict" in summary["fixed-time"] and summary["fixed-time"]["devices"]
    assert (out / "region.png").exists() and (out / "settling_vs_norm.png").exists()


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--box", "-1"], "--box"),
        (["--grid", "2"], "--grid"),
        (["--grid", "2,1"], "--grid"),
        (["--ball", "3,1"], "--ball"),
        (["--x0-file", "/nope.csv"], "cannot read"),
        (["--x0-file", "/dev/zero"], "--x0-file /dev/zero: larger than 256 MiB"),  # no end
        (["--x0-file", os.devnull], "is empty: expected one initial state per row"),
        (["--x0-file", "comments.csv"], "holds no initial states"),  # one line, no warning
        (["--n", "0"], "--n"),
        (["--perturb", "q=0.1"], "--perturb"),
        (["--perturb", "m=1.5"], "spread"),
    ],
)
def test_cli_montecarlo_bad_input(tmp_path, capsys, argv, message):
    out = tmp_path / "never"
    (tmp_path / "comments.csv").write_text("# a header, and no rows\n")
    argv = [str(tmp_path / a) if a == "comments.csv" else a for a in argv]
    rc = main(["montecarlo", "--preset", "paper-case1-damped", *argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1 and not out.exists()


def test_balanced_chunk_limits_padding():
    from fxt_jax.analysis.batch import balanced_chunk

    assert balanced_chunk(10_000, 4096, 2) == 3334  # 3 calls of 3334, not 3 of 4096
    assert (
        balanced_chunk(37, 64, 1) == 37
        and balanced_chunk(5, 8, 2) == 6
        and balanced_chunk(1, 4096, 2) == 2
    )


def test_run_batch_compiles_once_per_shape():
    from fxt_jax.analysis import batch as mc

    x0s = sample_initial_states(Sampling("box", 3.0), 2, 20, seed=3)
    run_batch(P, x0s, SimOptions(t1=0.5), chunk=8, segment=100)
    sizes = [f._cache_size() for f in (mc._batch_start, mc._batch_advance, mc._batch_finish)]
    assert min(sizes) >= 1
    other = sample_initial_states(Sampling("box", 1.0), 2, 20, seed=4)
    run_batch(
        P.replace(psi=np.float64(0.3), delta=np.array([3.0, 4.0])),
        other,
        SimOptions(t1=0.5),
        chunk=8,
        segment=100,
    )
    assert [
        f._cache_size() for f in (mc._batch_start, mc._batch_advance, mc._batch_finish)
    ] == sizes


def test_a_small_fixed_step_batch_loops_rk4s_stages_and_a_large_one_writes_them_out(monkeypatch):
    """run_batch's rule (batch.LOOPED_STEP_SAMPLES): the plan it builds, caught before any
    compilation, loops the stages up to that many step-samples per device and not past it."""
    import jax

    from fxt_jax.analysis import batch as mc

    plans, real = [], mc.plan_for

    def caught(*args, **kw):
        plans.append(real(*args, **kw))
        raise KeyboardInterrupt  # (stops the batch before it compiles)

    monkeypatch.setattr(mc, "plan_for", caught)
    options = SimOptions(t1=1.0, integrator="rk4")
    edge = mc.LOOPED_STEP_SAMPLES * len(jax.devices()) // options.n_steps
    for count in (20, edge, edge + 1):
        with pytest.raises(KeyboardInterrupt):
            run_batch(P, np.zeros((count, 2)), options)
    assert [p.looped for p in plans] == [True, True, False]


def test_float32_run_batch_matches_float64_statuses():
    x0s = sample_initial_states(Sampling("box", 2.0), 2, 12, seed=21)
    r64 = run_batch(P, x0s, SimOptions(t1=4.0))
    r32 = run_batch(P, x0s, SimOptions(t1=4.0, dtype="float32"))
    s32, s64 = r32.summary, r64.summary
    assert s32.settling_time.dtype == np.float32 and s64.settling_time.dtype == np.float64
    np.testing.assert_array_equal(s32.status, s64.status)
    settled = s64.status == Status.SETTLED
    assert settled.sum() >= 6
    np.testing.assert_allclose(s32.settling_time[settled], s64.settling_time[settled], atol=0.02)


def test_order_three_plant_through_run_batch_equals_single_rollouts():
    from fxt_jax.sim.engine import rollout

    p3 = presets.get("chain3")
    x0s = sample_initial_states(Sampling("box", 0.3), 3, 5, seed=2)
    res = run_batch(p3, x0s, SimOptions(t1=0.5, integrator="rk4"), chunk=4, segment=200)
    assert res.summary.final_abs.shape == (5, 3)
    for i, x0 in enumerate(x0s):
        one = rollout(p3.replace(x0=x0), SimOptions(t1=0.5, integrator="rk4")).summary
        assert int(one.status) == res.summary.status[i]
        np.testing.assert_allclose(np.asarray(one.final_abs), res.summary.final_abs[i], rtol=1e-12)


def test_cli_montecarlo_ball_file_and_perturb_succeed(tmp_path, capsys):
    out = tmp_path / "ball"
    assert (
        main(
            [
                "montecarlo",
                "--preset",
                "paper-case1-damped",
                "--ball",
                "0.5,1.0",
                "--n",
                "6",
                "--t1",
                "2",
                "--perturb",
                "m=0.2,L=0.1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    data = np.load(out / "samples.npz")
    norms = np.linalg.norm(data["x0"], axis=1)
    assert norms.min() >= 0.5 - 1e-12 and norms.max() <= 1.0 + 1e-12
    assert np.all(np.abs(data["knob_m"] - 1) <= 0.2) and np.all(np.abs(data["knob_L"] - 1) <= 0.1)
    assert np.ptp(data["knob_m"]) > 0 and np.ptp(data["knob_L"]) > 0  # drawn per sample
    summary = json.loads((out / "summary.json").read_text())
    assert (
        summary["scenario"]["m"] == {"scale": [0.8, 1.2]} and summary["sampling"]["kind"] == "ball"
    )
    assert summary["scenario"]["name"] == "perturbed (m=0.2,L=0.1)"
    csv = tmp_path / "x0.csv"
    csv.write_text("# x1, x2\n0.1, 0.2\n-0.3, 0.4\n0.5, -1.5\n")
    out2 = tmp_path / "file"
    assert (
        main(
            [
                "montecarlo",
                "--preset",
                "paper-case1-damped",
                "--x0-file",
                str(csv),
                "--t1",
                "5",
                "--out",
                str(out2),
            ]
        )
        == 0
    )
    capsys.readouterr()
    data = np.load(out2 / "samples.npz")
    np.testing.assert_array_equal(data["x0"], [[0.1, 0.2], [-0.3, 0.4], [0.5, -1.5]])
    assert list(data["status"]) == ["settled"] * 3


def test_a_perturbed_scenario_is_named_as_perturbed():
    """Outputs must not present a perturbed world under the scenario's own name."""
    from fxt_jax.analysis.montecarlo import with_perturbation
    from fxt_jax.sim.scenario import load_spec

    spec = with_perturbation(load_spec("robust-arm"), {"m": 0.2}, P)
    assert spec.name == "robust-arm perturbed (m=0.2)" and spec.knobs["m"] == {"scale": [0.8, 1.2]}
    assert with_perturbation(None, {"m": 0.2, "L": 0.1}, P).name == "perturbed (m=0.2,L=0.1)"
    assert with_perturbation(load_spec("robust-arm"), None, P).name == "robust-arm"
