"""Error-controlled steps per trajectory (``integrator="adaptive"``): against a fine fixed
step, per lane in a batch, without retracing, and refused where it does not apply."""

import numpy as np
import pytest

from fxt_jax.analysis import batch
from fxt_jax.errors import InputError
from fxt_jax.params import presets
from fxt_jax.sim import adaptive_solve, embedded
from fxt_jax.sim.engine import rollout, simulate
from fxt_jax.sim.metrics import SoftSettings, Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.scenario import ScenarioSpec

P = presets.get("paper-case1-damped")
ADAPTIVE = SimOptions(t1=4.0, integrator="adaptive", rtol=1e-7, atol=1e-7, h_min=1e-3)
# a few dozen states of the [-3, 3]^2 box: settled ones and ones that diverge
STATES = np.random.default_rng(7).uniform(-3, 3, (24, 2))


@pytest.fixture(scope="module")
def runs():
    fine = batch.run_batch(P, STATES, SimOptions(t1=4.0, dt=2e-4, integrator="rk4"))
    return fine, batch.run_batch(P, STATES, ADAPTIVE)


def test_statuses_and_settling_times_match_a_fine_fixed_step(runs):
    fine, ad = runs
    f, a = fine.summary, ad.summary
    np.testing.assert_array_equal(a.status, f.status)
    settled = f.status == Status.SETTLED
    assert 5 <= settled.sum() < len(STATES)  # both kinds are there
    # the fixed step reads the first sample after the crossing: up to 2e-4 late
    np.testing.assert_allclose(a.settling_time[settled], f.settling_time[settled], atol=1e-3)
    np.testing.assert_allclose(a.effort[settled], f.effort[settled], rtol=2e-3)
    # the residual chattering of x_2 near 0, where the powers are non-Lipschitz, depends on
    # the step (here at the step floor): its tail maximum agrees to a few 1e-4, eps = 0.02
    np.testing.assert_allclose(a.tail_max[settled], f.tail_max[settled], atol=5e-4)
    diverged = f.status == Status.DIVERGED
    np.testing.assert_allclose(a.t_fail[diverged], f.t_fail[diverged], atol=2e-3)
    np.testing.assert_array_equal(a.runaway, f.runaway)


def test_accepted_and_rejected_steps_are_reported_per_sample(runs):
    _, ad = runs
    acc, rej = ad.steps["accepted"], ad.steps["rejected"]
    assert acc.shape == rej.shape == (len(STATES),)
    assert np.all(acc >= 1) and np.all(rej >= 0) and rej.sum() > 0
    assert ad.steps_simulated == int(acc.sum() + rej.sum())
    # a settled 4 s trajectory takes far fewer steps than 4000 fixed ones of 1e-3
    assert np.median(acc[ad.summary.status == Status.SETTLED]) < 500
    assert "accepted_steps" in ad.to_dict()


def test_vmapped_lanes_equal_single_trajectories(runs):
    """A lane of a batch is the trajectory alone: to rounding when it is alone in its chunk;
    beside other lanes the last bits of a vectorised power differ, a step can be accepted
    on one side of the tolerance and not the other, and the two agree to the tolerance."""
    _, ad = runs
    for i in (0, 5, 11):
        one = rollout(P.replace(x0=STATES[i]), ADAPTIVE)
        alone = batch.run_batch(P, STATES[i : i + 1], ADAPTIVE)
        for key in ("status", "settling_time", "effort", "t_fail"):
            np.testing.assert_allclose(
                float(getattr(one.summary, key)), getattr(alone.summary, key)[0], rtol=1e-12
            )
        assert int(one.steps["accepted"]) == alone.steps["accepted"][0]
        assert int(one.steps["rejected"]) == alone.steps["rejected"][0]
        assert int(one.summary.status) == ad.summary.status[i]
        np.testing.assert_allclose(
            float(one.summary.settling_time), ad.summary.settling_time[i], atol=2e-4
        )
        np.testing.assert_allclose(float(one.summary.effort), ad.summary.effort[i], rtol=1e-4)


def test_divergence_is_detected_per_lane():
    x0s = np.array([[0.5, -1.5], [3.0, 3.0], [-0.2, 0.4], [-3.0, -2.5]])
    ad = batch.run_batch(P, x0s, SimOptions(t1=2.0, integrator="adaptive"))
    fixed = batch.run_batch(P, x0s, SimOptions(t1=2.0, integrator="rk4"))
    np.testing.assert_array_equal(ad.summary.status, fixed.summary.status)
    bad = fixed.summary.status == Status.DIVERGED
    assert bad.tolist() == [False, True, False, True]
    assert np.all(np.isfinite(ad.summary.t_fail[bad])) and np.all(np.isinf(ad.summary.t_fail[~bad]))
    np.testing.assert_allclose(ad.summary.t_fail[bad], fixed.summary.t_fail[bad], atol=2e-3)


def test_no_retracing_for_other_numbers():
    options = SimOptions(t1=1.0, integrator="adaptive")
    rollout(P, options)
    before = adaptive_solve._rollout._cache_size()
    other = P.replace(x0=np.array([1.0, 0.3]), psi=np.float64(2.0))
    rollout(other, options.replace(rtol=1e-5, atol=1e-6, t1=1.5, eps=0.03))
    rollout(presets.get("paper-case2-damped"), options)
    assert adaptive_solve._rollout._cache_size() == before
    funcs = (batch._batch_start, batch._batch_advance, batch._batch_finish)
    batch.run_batch(P, STATES[:3], options)
    sizes = [f._cache_size() for f in funcs]
    batch.run_batch(P, STATES[3:6] * 0.5, options.replace(atol=1e-6, eps=0.03, t1=1.2))
    assert [f._cache_size() for f in funcs] == sizes


def test_stored_trajectory_is_on_the_grid_and_close_to_fixed_steps():
    ad = simulate(P, 4.0, 1e-2, integrator="adaptive", rtol=1e-8, atol=1e-9)
    rk = simulate(P, 4.0, 1e-3)
    assert ad.t.shape == (401,) and ad.x.shape == (401, 2)
    np.testing.assert_allclose(ad.t, np.arange(401) * 1e-2, atol=1e-12)
    np.testing.assert_allclose(ad.x, rk.x[::10], atol=2e-5)
    np.testing.assert_allclose(ad.u, rk.u[::10], atol=1e-3, rtol=1e-3)
    np.testing.assert_allclose(ad.effort, rk.effort[::10], rtol=1e-4, atol=1e-6)
    assert bool(np.all(ad.alive)) and int(ad.summary.status) == Status.SETTLED


def test_every_pair_converges_on_a_smooth_problem():
    """The tableaus: the error estimate falls at the lower order of each pair."""
    import jax.numpy as jnp

    f = lambda t, z: (jnp.stack([z[1], -z[0]]), None)  # noqa: E731
    for tab in embedded.PAIRS.values():
        errs = []
        for h in (0.1, 0.05):
            z1, err, _, _ = embedded.attempt(
                tab, f, 0.0, jnp.array([1.0, 0.0]), f(0, jnp.array([1.0, 0.0]))[0], h
            )
            assert abs(float(z1[0]) - np.cos(h)) < 10 * h ** (tab.order + 2)
            errs.append(float(jnp.max(jnp.abs(err))))
        assert 2 ** (tab.order + 1) * 0.7 < errs[0] / errs[1] < 2 ** (tab.order + 1) * 1.4


def test_looped_stages_are_the_written_out_attempt_with_the_controllers_record():
    """AdaptivePlan.looped's attempt (embedded.attempt_looped) against the written-out one, on
    a field whose report is a record of arrays as the closed loop's is: the same step, error,
    last stage and last report, to the order of the sums."""
    import collections

    import jax
    import jax.numpy as jnp

    Report = collections.namedtuple("Report", "u s")

    def f(t, z):
        return jnp.stack([z[1], -jnp.sin(z[0]) * (1.0 + t)]), Report(z[0] * t, jnp.stack([t, -t]))

    z0 = jnp.array([0.9, -0.4])
    for tab in embedded.PAIRS.values():
        args = (0.2, z0, f(0.2, z0)[0], 0.05)
        written = embedded.attempt(tab, f, *args)
        looped = jax.jit(lambda *a, tab=tab: embedded.attempt_looped(tab, f, *a))(*args)
        for a, b in zip(jax.tree_util.tree_leaves(written), jax.tree_util.tree_leaves(looped)):
            np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-13, atol=1e-16)
        assert float(looped[3].s[0]) == pytest.approx(0.25)  # the report at t + h


def test_refused_where_it_does_not_apply():
    options = SimOptions(t1=1.0, integrator="adaptive")
    sampled = ScenarioSpec("sampled", {"u_max": 5.0, "control_period": 0.01})
    with pytest.raises(InputError, match="runs in batches"):
        rollout(P, options, scenario=sampled)
    with pytest.raises(InputError, match="stored sampled-data trajectory"):
        rollout(P, options, scenario=sampled, save=True)
    with pytest.raises(InputError, match="SimOptions.t1"):  # not whole periods
        rollout(P, options.replace(t1=1.005), scenario=sampled)
    with pytest.raises(InputError, match="noise without a control period"):
        rollout(P, options, scenario=ScenarioSpec("noise", {"noise": 1e-3}))
    with pytest.raises(InputError, match="step floor"):
        rollout(P, options, scenario=ScenarioSpec("fast", {"control_period": 1e-3}))
    with pytest.raises(InputError, match="SimOptions.max_steps"):
        rollout(P, options.replace(max_steps=50), scenario=sampled)
    with pytest.raises(InputError, match="SimOptions.integrator"):
        rollout(P, options, soft=SoftSettings())
    with pytest.raises(InputError, match="SimOptions.integrator"):
        rollout(P, options, checkpoint="step")
    with pytest.raises(InputError, match="SimOptions.rtol"):
        SimOptions(integrator="adaptive", rtol=0.0)
    with pytest.raises(InputError, match="SimOptions.max_steps"):
        rollout(P, options.replace(max_steps=20, rtol=1e-10, atol=1e-12))
    assert "rtol" not in SimOptions(integrator="rk4").as_dict() and "rtol" in SimOptions().as_dict()


def test_float32_takes_floor_steps_to_t1():
    """A high-gain state that rests on the step floor (t + h - t rounds in float32) and that
    RK4 at dt = 1e-3 settles too. (Not x0 = (-1.774, 1.458), where RK4 at 1e-3 diverges and
    at 1e-4 settles: there the floor steps chatter, and rounding decides between the two.)"""
    options = SimOptions(t1=2.0, integrator="adaptive", dtype="float32", rtol=1e-5, atol=1e-6)
    out = rollout(P.replace(x0=np.array([1.32470672, 2.00034722])), options)
    assert int(out.summary.status) == Status.SETTLED and int(out.steps["accepted"]) > 1000
    with pytest.raises(InputError, match="SimOptions.rtol"):
        options.replace(rtol=1e-7)


def test_command_line_flags():
    from fxt_jax.cli import build_parser
    from fxt_jax.cli.common import sim_options

    parser = build_parser()
    args = parser.parse_args(
        ["montecarlo", "--preset", "paper-case1-damped", "--integrator", "adaptive"]
        + ["--rtol", "1e-6", "--atol", "1e-8"]
    )
    options = sim_options(args)
    assert (options.integrator, options.rtol, options.atol) == ("adaptive", 1e-6, 1e-8)
    # the falsifier and region take it (their ascent's gradients stay on fixed steps); the
    # tuner, whose every run is gradient steps, does not
    for command in ("falsify", "region"):
        args = parser.parse_args(
            [command, "--preset", "paper-case1-damped", "--integrator", "adaptive"]
        )
        assert sim_options(args).integrator == "adaptive"
    with pytest.raises(SystemExit):
        parser.parse_args(["tune", "--preset", "paper-case1-damped", "--integrator", "adaptive"])


def test_a_small_batch_compiles_one_shape_whatever_its_stragglers():
    import jax

    jax.clear_caches()
    p = presets.get("paper-case1-damped")
    x0s = np.random.default_rng(3).uniform(-3, 3, (40, 2))
    options = SimOptions(t1=2.0, integrator="adaptive")
    few = batch.run_batch(p, x0s, options)  # 40 samples: straggler-sized chunks throughout
    assert batch._batch_advance._cache_size() == 1
    again = batch.run_batch(p, x0s, options, chunk=8)  # another shape, the same per sample
    np.testing.assert_array_equal(few.summary.status, again.summary.status)
    np.testing.assert_allclose(few.summary.settling_time, again.summary.settling_time, atol=1e-4)


@pytest.mark.parametrize("preset", ["tuned-robust-arm-defaults", "tuned-pid-robust-arm"])
def test_sampled_data_steps_stop_at_every_control_instant_and_match_fixed_rk4(preset):
    """Robust-arm (|u| <= 20, Tc = 10 ms, noise, drawn plants): the plant strides between
    instants, so the metrics of fixed RK4 at dt = 1e-3 (whose plant error is ~1e-11 here)
    come back to the integration tolerance, the settling time to within the fixed grid's dt."""
    from fxt_jax.sim.scenario import batch_inputs, load_spec

    p, spec = presets.get(preset), load_spec("robust-arm")
    x0s = np.random.default_rng(4).uniform(-3, 3, (24, 2))
    kw, _ = batch_inputs(spec, p, len(x0s), 9, "float64")
    fixed = batch.run_batch(p, x0s, SimOptions(t1=6.0, integrator="rk4"), **kw)
    ad = batch.run_batch(p, x0s, SimOptions(t1=6.0, integrator="adaptive"), **kw)
    f, a = fixed.summary, ad.summary
    np.testing.assert_array_equal(a.status, f.status)
    settled = f.status == Status.SETTLED
    assert settled.sum() >= 20
    # the fixed loop reports the first sample after the last exit, the adaptive one the exit
    lag = f.settling_time[settled] - a.settling_time[settled]
    assert np.all((lag >= -1e-6) & (lag <= 1e-3 + 1e-6)), lag
    np.testing.assert_allclose(a.effort, f.effort, rtol=1e-7)
    np.testing.assert_allclose(a.peak_u, f.peak_u, rtol=1e-7)
    np.testing.assert_allclose(a.chattering, f.chattering, rtol=1e-6)
    np.testing.assert_allclose(a.saturation_fraction, f.saturation_fraction, atol=2e-3)
    # at least one step per period (no step crosses an instant), few more
    assert np.all(ad.steps["accepted"] >= 600) and np.all(ad.steps["accepted"] < 700)


def test_sampled_data_steps_end_on_t1_in_float32():
    """t0 + N Tc rounds below t1 = 1.2 in float32: the last period still ends on t1, with no
    extra control instant (chattering and peak as the fixed loop's)."""
    from fxt_jax.sim.scenario import batch_inputs

    spec = ScenarioSpec("limited", {"u_max": 20.0, "control_period": 0.01, "noise": 1e-3})
    p = presets.get("tuned-case1")
    x0s = np.random.default_rng(5).uniform(-3, 3, (8, 2))
    kw, _ = batch_inputs(spec, p, len(x0s), 2, "float32")
    o = SimOptions(t1=1.2, dtype="float32", integrator="rk4")
    fixed = batch.run_batch(p, x0s, o, **kw).summary
    ad = batch.run_batch(p, x0s, o.replace(integrator="adaptive", rtol=1e-5, atol=1e-6), **kw)
    np.testing.assert_allclose(ad.summary.chattering, fixed.chattering, rtol=1e-3)
    np.testing.assert_allclose(ad.summary.peak_u, fixed.peak_u, rtol=1e-4)
    assert np.all(ad.steps["accepted"] >= 120)


def test_auto_takes_adaptive_steps_where_they_pay_and_says_why_not_elsewhere():
    from fxt_jax.sim.choice import SMALL_BATCH_STEPS, choose
    from fxt_jax.sim.scenario import load_spec

    o, arm = SimOptions(t1=10.0), load_spec("robust-arm")  # 10^4 steps; Tc = 10 ms
    big = SMALL_BATCH_STEPS // o.n_steps
    assert choose(o).integrator == "adaptive"  # a single continuous trajectory
    assert choose(o, batch=True, samples=big).integrator == "adaptive"
    small = choose(o, batch=True, samples=big - 1)
    assert small.integrator == "rk4" and f"{big - 1} x {o.n_steps} steps" in small.reason
    assert choose(o, arm, batch=True, samples=big).integrator == "adaptive"
    for chosen, why in (
        (choose(o, arm, batch=True, samples=big, save=True), "single sampled-data"),
        (choose(o, arm), "single sampled-data"),
        (choose(o, gradient=True), "gradients"),
        (choose(o.replace(dtype="float32")), "resolution"),
        (choose(o.replace(max_steps=999), arm, batch=True, samples=big), "step budget"),
    ):
        assert chosen.integrator == "rk4" and why in chosen.reason
        assert chosen.record() == {
            "integrator": "rk4",
            "requested": "auto",
            "reason": chosen.reason,
        }
    asked = choose(o.replace(integrator="adaptive"), batch=True, samples=1)
    assert (asked.integrator, asked.reason) == ("adaptive", "as asked")
    assert "auto" not in asked.describe() and "dopri5" in asked.describe()


def test_first_zero_is_the_straight_line_estimate_of_the_first_sign_change():
    from fxt_jax.sim.adaptive import first_zero

    assert float(first_zero(np.array([1.0, -2.0]), np.array([-3.0, -1.0]))) == 0.25
    # the earlier of two zeros; a value that keeps its sign does not count
    assert float(first_zero(np.array([1.0, 4.0, 2.0]), np.array([-1.0, -4.0, 1.0]))) == 0.5
    assert float(first_zero(np.array([0.0, 1.0]), np.array([1.0, 1.0]))) == 0.0  # zero at start
    assert float(first_zero(np.array([1.0, 2.0]), np.array([3.0, 4.0]))) == 1.0  # none
    assert float(first_zero(np.zeros((0,)), np.zeros((0,)))) == 1.0  # no switching values


def test_every_accepted_step_across_a_zero_is_on_the_floor_and_bracketed():
    """The solve's accepted steps (its stored rows) of a settling state whose vartheta_i
    cross 0 eight times: each step over which one changes sign is a floor step, and the
    bracket spends few floor steps elsewhere (retrying at the floor from a rejected step's
    start took 30 floor steps across no zero here, the bracket 12)."""
    import jax
    import jax.numpy as jnp

    from fxt_jax.params.paramset import cast_params
    from fxt_jax.sim.adaptive import _field, _flat, clock, make, plan_for

    options = SimOptions(t1=3.0, integrator="adaptive")
    plan = plan_for(options)
    start, _, _, solve = make(plan)
    p = cast_params(P.replace(x0=np.array([1.2, -0.4])), jnp.float64)
    z0, unravel, _ = _flat(p, jnp.float64)
    rows = plan.max_steps + 1
    buf = (jnp.full((rows,), jnp.inf), jnp.zeros((rows,) + z0.shape),
           jnp.zeros((rows, 4) + z0.shape))  # fmt: skip
    carry, (T, Z, _) = jax.jit(lambda p: solve(p, clock(options), buf))(p)
    n = int(carry.acc.accepted) + 1
    f = _field(p, jnp.asarray(options.blowup), unravel)
    s = np.asarray(jax.vmap(lambda t, z: f(t, z)[1].s)(T[:n], Z[:n]))
    h = np.diff(np.asarray(T[:n]))
    across = np.any(np.sign(s[:-1]) != np.sign(s[1:]), axis=1)
    floor = h <= options.h_min * (1 + 1e-6)
    assert bool(carry.done) and float(T[n - 1]) == options.t1 and across.sum() >= 6
    assert np.all(floor[across])
    assert np.sum(floor & ~across) <= 2 * across.sum()
