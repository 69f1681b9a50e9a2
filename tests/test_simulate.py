"""The scan: gradients, transformations, dtypes, retracing, divergence and metrics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from fxt_jax.model.backstepping import control
from fxt_jax.params import presets
from fxt_jax.sim import engine as sim
from fxt_jax.sim.loop import initial_state
from fxt_jax.sim.metrics import Status, summary_to_dict
from fxt_jax.sim.options import SimOptions, n_steps_for

BASE = presets.get("paper-case1-damped")


def _scalar_of(p, t1=0.1, dt=1e-3):
    # rk4 named: check_grads' finite differences are plain calls, which auto runs adaptive
    tr = sim.simulate(p, t1=t1, dt=dt, integrator="rk4")
    return jnp.sum(tr.x[-1] ** 2) + 0.1 * tr.effort[-1] + tr.chi_hat[-1]


# one jitted gradient for every test that takes it: jitted, the gradient is one program,
# where an eager jax.grad's first call compiles a forward and a backward one (8.6 s against
# 4.3 s for a 1 s rollout here)
_grad_of_scalar = jax.jit(jax.grad(_scalar_of))


def test_check_grads_fwd_rev_finite_differences_on_short_horizon():
    def f(psi, ell, b, delta, x0):
        return _scalar_of(BASE.replace(psi=psi, ell=ell, b=b, delta=delta, x0=x0))

    args = (
        jnp.float64(1 / 16),
        jnp.float64(0.5),
        jnp.float64(-2 / 7),
        jnp.array([2.0, 2.0]),
        jnp.array([0.5, -1.5]),
    )
    check_grads(f, args, order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-5, rtol=1e-5)


def test_grad_of_whole_param_set_is_finite_and_nonzero():
    g = _grad_of_scalar(BASE)
    leaves = jax.tree_util.tree_leaves(g)
    assert all(np.all(np.isfinite(np.asarray(leaf))) for leaf in leaves)
    assert (
        float(jnp.abs(g.psi)) > 0 and float(jnp.linalg.norm(g.x0)) > 0 and float(jnp.abs(g.b)) > 0
    )


def _all_finite(tree):
    return all(np.all(np.isfinite(np.asarray(leaf))) for leaf in jax.tree_util.tree_leaves(tree))


def test_gradients_finite_at_state_exactly_zero():
    p = BASE.replace(x0=np.zeros(2))
    assert _all_finite(_grad_of_scalar(p))
    assert _all_finite(
        jax.jacfwd(lambda x0: sim.simulate(BASE.replace(x0=x0), 0.05, 1e-3).x[-1])(jnp.zeros(2))
    )


def test_gradients_finite_when_an_error_variable_is_exactly_zero():
    # choose x_2(0) = sigma_2(0) so that vartheta_2(0) == 0 exactly
    law = jax.jit(lambda p: control(initial_state(p), p))  # op by op it compiled for 9 s
    start = BASE.replace(x0=np.array([0.5, 0.0]))
    s2 = float(law(start).sigma[1])
    p = BASE.replace(x0=np.array([0.5, s2]))
    v = law(p).vartheta
    assert float(v[1]) == 0.0
    assert _all_finite(_grad_of_scalar(p))


def test_vmap_over_x0_equals_loop():
    # the fixed step, exactly; adaptive lanes agree to their tolerance (tests/test_adaptive.py)
    x0s = jnp.array([[0.5, -1.5], [-0.3, 0.8], [0.0, 0.0], [1.0, 0.2]])
    batched = jax.vmap(lambda x0: sim.summarize(BASE.replace(x0=x0), 2.0, 1e-3, integrator="rk4"))(
        x0s
    )
    for i, x0 in enumerate(x0s):
        one = sim.summarize(BASE.replace(x0=x0), 2.0, 1e-3, integrator="rk4")
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(batched)):
            np.testing.assert_allclose(np.asarray(b)[i], np.asarray(a), rtol=1e-12, atol=1e-14)


def test_vmap_over_parameters_equals_loop():
    psis = jnp.array([0.05, 0.1, 0.3])
    batched = jax.vmap(
        lambda psi: sim.simulate(BASE.replace(psi=psi), 1.0, 1e-3, integrator="rk4").x[-1]
    )(psis)
    for i, psi in enumerate(psis):
        np.testing.assert_allclose(
            batched[i],
            sim.simulate(BASE.replace(psi=psi), 1.0, 1e-3, integrator="rk4").x[-1],
            rtol=1e-12,
        )


def test_jit_equals_no_jit():
    # ten steps: op by op, each costs a fraction of a second
    jitted = sim.simulate(BASE, 0.01, 1e-3, integrator="rk4")
    with jax.disable_jit():
        plain = sim.simulate(BASE, 0.01, 1e-3, integrator="rk4")
    np.testing.assert_allclose(np.asarray(plain.x), np.asarray(jitted.x), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(plain.u), np.asarray(jitted.u), rtol=1e-12, atol=1e-14)


def test_float32_close_to_float64_and_dtype_preserved():
    # both on RK4 (auto would run float32 there anyway, its tolerance being below float32's
    # resolution, and compile the adaptive solver for float64 alone)
    t64 = sim.simulate(BASE, 5.0, 1e-3, dtype=jnp.float64, integrator="rk4")
    t32 = sim.simulate(BASE, 5.0, 1e-3, dtype=jnp.float32, integrator="rk4")
    assert (
        t32.x.dtype == jnp.float32
        and t64.x.dtype == jnp.float64
        and t32.summary.effort.dtype == jnp.float32
    )
    assert np.max(np.abs(np.asarray(t32.x, np.float64) - np.asarray(t64.x))) < 1e-3
    assert int(t32.summary.status) == int(t64.summary.status) == Status.SETTLED
    assert abs(float(t32.summary.settling_time) - float(t64.summary.settling_time)) < 0.05


def test_no_retracing_for_same_shape_new_values():
    sim.summarize(BASE, 0.5, 1e-3, integrator="rk4")
    before = sim._rollout._cache_size()  # compiled programs of the one jitted rollout
    sim.summarize(
        BASE.replace(psi=np.float64(0.2), x0=np.array([0.1, 0.2])), 1.0, 2e-3, integrator="rk4"
    )  # new dt, same 500 steps
    sim.summarize(presets.get("paper-case2-damped"), 0.5, 1e-3, integrator="rk4")
    assert sim._rollout._cache_size() == before
    sim.summarize(BASE, 0.6, 1e-3, integrator="rk4")  # another number of steps is another shape
    assert sim._rollout._cache_size() == before + 1


def test_integrators_converge_at_their_order():
    # over the first 0.2 s, against RK4 at 1.25e-4. RK4 measures ~2.8, not 4: the fractional
    # powers sig^a with a < 2 limit the vector field's smoothness (docs/paper-notes.md)
    ref = np.asarray(sim.simulate(BASE, 0.2, 1.25e-4, integrator="rk4").x[-1])

    def error(integrator, dt):
        return np.max(
            np.abs(np.asarray(sim.simulate(BASE, 0.2, dt, integrator=integrator).x[-1]) - ref)
        )

    euler_order = np.log2(error("euler", 2e-3) / error("euler", 1e-3))
    rk4_order = np.log2(error("rk4", 4e-3) / error("rk4", 2e-3))
    assert 0.8 < euler_order < 1.2, euler_order
    assert rk4_order > 2.5 and rk4_order > euler_order + 1.5, (rk4_order, euler_order)
    with pytest.raises(ValueError, match="integrator"):
        sim.simulate(BASE, 1.0, 1e-3, integrator="rk45")


def test_looped_rk4_step_is_the_written_out_step():
    """rk4_looped (one rollout's step) against rk4_step (a batch's) on a pytree state with a
    time-varying field: the same numbers to rounding, and the first stage's aux."""
    from fxt_jax.sim.integrators import rk4_looped, rk4_step

    def f(t, y):
        dy = {"a": -y["a"] * jnp.sin(3.0 * t) + y["b"][0], "b": jnp.tanh(y["b"]) * y["a"]}
        return dy, {"u": y["a"] * t, "t": t}

    y = {"a": jnp.asarray(0.7), "b": jnp.asarray([-1.3, 2.1])}
    written, looped = (
        jax.jit(step, static_argnums=0)(f, 0.3, y, 0.05) for step in (rk4_step, rk4_looped)
    )
    for a, b in zip(jax.tree_util.tree_leaves(written), jax.tree_util.tree_leaves(looped)):
        np.testing.assert_array_max_ulp(np.asarray(a), np.asarray(b), maxulp=4)
    assert float(looped[1]["t"]) == 0.3 and float(looped[1]["u"]) == pytest.approx(0.21)
    assert abs(float(looped[0]["a"]) - 0.7) > 1e-3  # a real step was taken


def test_bad_horizon_is_an_error():
    with pytest.raises(ValueError, match="does not divide"):
        n_steps_for(1.0, 0.3)
    with pytest.raises(ValueError, match="positive"):
        n_steps_for(1.0, 0.0)


def test_divergence_is_detected_reported_and_kept_out_of_gradients():
    """Over 0.1 s, the horizon of the gradient tests above (their compiled programs serve);
    a diverged sample inside a vmapped batch's gradient is the tuner's loss in
    tests/test_tuning.py (test_forward_mode_gradient_equals_reverse_mode)."""
    p = BASE.replace(x0=np.array([2.0, 2.0]))  # chi_hat runs away: finite-time escape near 0.03 s
    tr = sim.simulate(p, 0.1, 1e-3, integrator="rk4")
    s = summary_to_dict(tr.summary)
    assert s["status"] == "diverged" and 0.0 < s["diverged_at"] < 0.1
    assert np.all(np.isfinite(np.asarray(tr.x))) and not bool(tr.alive[-1]) and bool(tr.alive[0])
    assert all(np.isfinite(v) for v in (s["effort"], s["peak_u"], s["settling_time"]))
    # the gradient through the diverged trajectory is finite and not all zero (its part before
    # the escape), beside a live trajectory's
    g = _grad_of_scalar(p)
    assert _all_finite(g) and float(g.psi) != 0.0
    assert float(_grad_of_scalar(BASE.replace(x0=np.array([0.5, -1.5]))).psi) != 0.0
    assert int(sim.summarize(p, 0.1, 1e-3, integrator="rk4").status) == Status.DIVERGED


def test_in_scan_metrics_match_stored_trajectory():
    tr = sim.simulate(BASE, 10.0, 1e-3, integrator="rk4")  # the sample rule on the fixed grid
    t, x, u = np.asarray(tr.t), np.asarray(tr.x), np.asarray(tr.u)
    outside = np.nonzero(np.max(np.abs(x), axis=1) > 0.02)[0]
    s = tr.summary
    assert float(s.settling_time) == pytest.approx(t[outside[-1] + 1])
    assert float(s.peak_u) == pytest.approx(np.max(np.abs(u)))
    np.testing.assert_allclose(np.asarray(s.final_abs), np.abs(x[-1]))
    np.testing.assert_allclose(np.asarray(s.tail_max), np.max(np.abs(x[t >= 9.0 - 1e-9]), axis=0))
    trapezoid = np.sum((u[1:] ** 2 + u[:-1] ** 2) / 2) * 1e-3
    assert float(s.effort) == pytest.approx(trapezoid, rel=1e-3)


def test_not_settled_reports_horizon():
    s = sim.summarize(presets.get("paper-case2"), 20.0, 1e-3)
    assert summary_to_dict(s)["status"] == "not_settled" and float(s.settling_time) == 20.0


def test_third_order_plant_runs_and_differentiates():
    """Forward mode through the order-3 loop, in x0 and a gain (reverse mode at order 3 is
    the falsifier's ascent on motor-arm, tests/test_plants.py, whose worst case would be NaN
    otherwise; at order 2 it is checked above)."""
    p = presets.get("chain3")
    effort = lambda x0, psi: sim.summarize(p.replace(x0=x0, psi=psi), 0.2, 1e-3).effort  # noqa: E731
    d_x0, d_psi = jax.jacfwd(effort, argnums=(0, 1))(jnp.asarray(p.x0), jnp.asarray(p.psi))
    assert d_x0.shape == (3,) and _all_finite((d_x0, d_psi)) and float(jnp.abs(d_x0).sum()) > 0
    assert sim.simulate(p, 0.2, 1e-3).x.shape == (201, 3)


def test_checkpoint_placements_give_the_same_value_and_gradient():
    """Where the rollout's scan keeps its carries is the engine's, whatever the controller:
    PID (with its integrator state) compiles each reverse pass in a second, where the
    paper's law takes about twenty; its reverse-mode gradients are checked elsewhere here."""
    from fxt_jax.sim.engine import CHECKPOINTS, rollout
    from fxt_jax.sim.metrics import SoftSettings

    p = presets.get("pid").replace(x0=jnp.array([0.7, -1.2]))

    def objective(kp, checkpoint):
        r = rollout(
            p.replace(gains={**p.gains, "kp": kp}),
            SimOptions(t1=0.666, dt=2e-3),
            soft=SoftSettings(),
            checkpoint=checkpoint,
        )
        return r.soft.last_outside + 1e-3 * r.summary.effort

    ref = jax.value_and_grad(objective)(jnp.float64(75.0), "none")
    for checkpoint in CHECKPOINTS[1:]:  # 333 steps: 18 blocks of 18 and a tail of 9 for "nested"
        got = jax.value_and_grad(objective)(jnp.float64(75.0), checkpoint)
        np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-12)
    assert float(ref[1]) != 0.0


def test_crossing_fraction_interpolates_the_log_of_the_band():
    import jax.numpy as jnp

    from fxt_jax.sim import metrics

    acc = metrics.init_accumulator(2, jnp.float64)._replace(
        last_outside=jnp.asarray(7, jnp.int32),
        m_outside=jnp.asarray(0.04),
        m_after=jnp.asarray(0.01),
    )
    assert float(metrics.crossing_fraction(acc, 0.02)) == pytest.approx(0.5, abs=1e-15)
    # a next sample that is not below the last outside one: the whole step (the sample rule)
    flat = acc._replace(m_after=jnp.asarray(0.04))
    assert float(metrics.crossing_fraction(flat, 0.02)) == 1.0


def test_crossing_settling_time_does_not_move_with_the_step():
    """On the sample rule a coarser dt moves the settling time by up to dt; located at the
    crossing it stays within a fraction of the fine value (and never above the sample one)."""
    p = presets.get("paper-case1-damped")
    fine = float(sim.summarize(p, t1=8.0, dt=1e-4, settle="crossing").settling_time)
    for dt in (2e-3, 4e-3):
        sample = float(sim.summarize(p, t1=8.0, dt=dt).settling_time)
        crossing = float(sim.summarize(p, t1=8.0, dt=dt, settle="crossing").settling_time)
        assert crossing <= sample and sample - crossing < dt + 1e-12
        assert abs(crossing - fine) < 0.2 * dt, (dt, crossing, fine, sample)
