"""The baseline controllers (docs/baselines.md: PID, linear ADRC, super-twisting) against the
independent reference in reference_baselines.py, written from the documentation only.

Continuous loop: the library's RK4 at dt against DOP853 at tight tolerances (super-twisting:
RK4 at dt / 8, its switching defeats an adaptive solver), and, where the loop switches
(conditional integration, sign(s)), against the reference's own RK4 at dt, which isolates the
equations from the integrator. Sampled-data loop: the robust-arm knobs (|u| <= 20, Tc = 10 ms,
noise 1e-3) with the library's noise rows. Then gradients and the documented default gains.
"""

import functools
import math
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_baselines as ref

import fxt_jax
from fxt_jax.cli.common import load_params
from fxt_jax.params import presets, schema
from fxt_jax.sim.engine import rollout
from fxt_jax.sim.loop import initial_state
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.sampled_data import measured
from fxt_jax.sim.scenario import ScenarioSpec, fixed

DT = 5e-4  # continuous loop
SIGNAL = {"pid": "z", "adrc": "zhat", "sta": "v"}
#: max |x - x_ref| in the continuous loop against the converged reference. RK4 at dt = 5e-4 is
#: ~1e-8 from it where the loop is smooth; a switch (conditional integration, sign(s)) falls
#: inside an RK4 step, which makes the library's error first order there (measured: PID with
#: conditional integration 3.8e-4, super-twisting 1.2e-3 .. 3.2e-3).
TOL_X = {"pid": 1e-5, "adrc": 1e-5, "sta": 5e-3}
TOL_X_SWITCHING_PID = 1e-3
ROBUST_ARM = {"u_max": 20.0, "control_period": 0.01, "noise": 1e-3}


def _sets(controller, x0, **gains):
    """(JSON dict, ParamSet) of a baseline preset with x0 and gains changed."""
    d = presets.as_dict(controller)
    d["x0"] = list(map(float, x0))
    d["gains"].update(gains)
    return d, schema.from_dict(d)


def _library(p, t1, dt, knobs=None, seed=0):
    """(Trajectory, World) of the library's loop on RK4 at dt (the reference's own RK4 mode
    checks its arithmetic), under a scenario of fixed knobs if given."""
    if not knobs:
        return fxt_jax.simulate(p, t1=t1, dt=dt, integrator="rk4"), None
    spec = ScenarioSpec("test", knobs)
    q, world = fixed(spec, p, seed=seed)
    options = SimOptions(t1=t1, dt=dt, integrator="rk4")
    out = rollout(q, options, save=True, scenario=spec, world=world)
    return out.trajectory, world


def _noise_rows(p, world, periods):
    """The noise the library adds to samples 0..periods (the same formula, a zero state)."""
    y = initial_state(p.replace(x0=np.zeros(p.n)), jnp.float64)
    return np.stack([np.asarray(measured(y, world, j).x) for j in range(periods + 1)])


def _status(tr):
    return Status(int(tr.summary.status)).label


def _agree(tr, theirs, t1, tol_x, settle_tol, tol_c=None, every=1, controller=None):
    """Status equal, settling times within ``settle_tol``, x within ``tol_x``; the controller
    state (every ``every``-th sample: the period boundaries) within ``tol_c``."""
    status, t_settle = ref.settling(theirs, t1)
    assert _status(tr) == status
    if status == "settled":
        assert abs(float(tr.summary.settling_time) - t_settle) <= settle_tol
    assert len(theirs["t"]) == len(tr.t)
    err_x = np.max(np.abs(np.asarray(tr.x) - theirs["x"]))
    assert err_x < tol_x, err_x
    if tol_c is not None:
        key = SIGNAL[controller]
        mine = np.asarray(tr.signals[key])[::every]
        err_c = np.max(np.abs(mine - theirs[key][::every]))
        assert err_c < tol_c * (1 + np.max(np.abs(theirs[key]))), err_c
    return err_x


# --------------------------------------------------------------------- default gains


def test_default_gains_are_the_documented_formulas():
    # the numbers docs/baselines.md prints for the arm (n = 2, g = 1)
    printed = {
        "pid": {"kp": 75, "kd": 15, "ki": 125, "kb": 0},
        "adrc": {"w_c": 5, "w_o": 25, "b0": 1},
        "sta": {"c1": 5, "k1": 15, "k2": 110},
    }
    for controller, numbers in printed.items():
        gains = presets.as_dict(controller)["gains"]
        assert gains == pytest.approx(ref.default_gains(controller, 2, 1.0), rel=1e-14, abs=0)
        assert gains == pytest.approx(numbers, rel=1e-14, abs=0)
    # --controller on another set: order 3 (chain3, g = 1) and the arm with N = 2 (g = 1/2)
    for preset, overrides, n, g in [
        ("chain3", [], 3, 1.0),
        ("paper-case1", ["plant_constants.N=2"], 2, 0.5),
    ]:
        for controller in ("pid", "adrc", "sta"):
            args = types.SimpleNamespace(
                preset=preset, params=None, overrides=overrides, controller=controller
            )
            p = load_params(args)
            got = {k: float(v) for k, v in p.gains.items()}
            assert got == pytest.approx(ref.default_gains(controller, n, g), rel=1e-14, abs=0), (
                preset,
                controller,
            )
            assert p.controller == controller and p.plant == presets.get(preset).plant


def test_default_formulas_place_the_poles_at_minus_w():
    """A check of the reference's own formulas: (s + w)^(n+1) for PID over g, (s + w)^(n-1)
    for the sliding surface, all ADRC observer/controller poles at -w_o / -w_c."""
    for n in (2, 3, 4):
        g, w = 0.5, 5.0
        pid = ref.default_gains("pid", n, g)
        ks = [pid["kp"], pid["kd"]] + [pid[f"kd{j}"] for j in range(2, n)]
        # closed loop y^(n) = g u, u = -(ki z + sum k_j y^(j-1)), z' = y: s^(n+1) + g(...)
        poly = [1.0] + [g * k for k in reversed(ks)] + [g * pid["ki"]]
        np.testing.assert_allclose(np.roots(poly), -w, atol=2e-2 * w)
        sta = ref.default_gains("sta", n, g)
        surface = [1.0] + [sta[f"c{i}"] for i in range(n - 1, 0, -1)]
        np.testing.assert_allclose(np.poly1d(surface).coeffs, np.poly([-w] * (n - 1)))
        adrc = ref.ADRC(ref.default_gains("adrc", n, g), n)
        np.testing.assert_allclose(np.linalg.eigvals(adrc.M), -5 * w, atol=0.05 * w)
        chain = np.diag(np.ones(n - 1), 1)
        chain[-1] -= adrc.k  # y^(n) = -(k . y) after cancelling F with b0 = g
        np.testing.assert_allclose(np.linalg.eigvals(chain), -w, atol=0.05 * w)
    assert ref.default_gains("sta", 2, 1.0)["k2"] == pytest.approx(1.1 * 4 * 25)
    assert math.isclose(ref.default_gains("sta", 2, 1.0)["k1"], 1.5 * math.sqrt(100))


# ----------------------------------------------------------------- the continuous loop


@pytest.mark.parametrize("controller", ["pid", "adrc", "sta"])
def test_short_saturated_run_matches_the_reference_and_its_same_step_rk4(controller):
    """Fast tier: x0 = [2.5, -2.8], |u| <= 5 with anti-windup, 2 s."""
    d, p = _sets(controller, [2.5, -2.8])
    t1, u_max = 2.0, 5.0
    tr, _ = _library(p, t1, DT, {"u_max": u_max})
    assert float(tr.summary.saturation_fraction) > 0.05  # the limit binds
    assert float(np.max(np.abs(tr.u))) <= u_max
    # the same equations with the library's integrator: rounding only
    same = ref.simulate(d, t1, DT, u_max=u_max, rk4_substeps=1)
    np.testing.assert_allclose(np.asarray(tr.x), same["x"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(tr.u), same["u"], rtol=0, atol=1e-8)
    key = SIGNAL[controller]
    np.testing.assert_allclose(np.asarray(tr.signals[key]), same[key], rtol=1e-10, atol=1e-9)
    # and the converged reference (super-twisting: RK4 at dt / 4 to stay fast)
    tight = ref.simulate(d, t1, DT, u_max=u_max, rk4_substeps=4 if controller == "sta" else None)
    tol = TOL_X_SWITCHING_PID if controller == "pid" else TOL_X[controller]
    err = np.max(np.abs(np.asarray(tr.x) - tight["x"]))
    assert err < tol, err
    assert float(tr.summary.saturation_fraction) == pytest.approx(
        tight["saturation_fraction"], abs=0.01
    )


# super-twisting's reference costs 25-30 s of processor time a state (the switching holds
# solve_ivp to tiny steps): two states for it, rest and the far corner, four for the others
CONTINUOUS_CASES = [
    (controller, x0)
    for x0 in ([0.0, 0.0], [2.5, -2.8], [0.5, -1.5], [1.0, -5.0])
    for controller in ("pid", "adrc", "sta")
    if controller != "sta" or x0 in ([0.0, 0.0], [2.5, -2.8])
]


@pytest.mark.parametrize("controller,x0", CONTINUOUS_CASES)
def test_continuous_loop_matches_the_reference(controller, x0):
    d, p = _sets(controller, x0)
    t1 = 5.0
    tr, _ = _library(p, t1, DT)
    theirs = ref.simulate(d, t1, DT)
    # settling: a few dt where the loop is smooth; super-twisting's first-order switching
    # error moves the last exit by up to 4 dt (measured)
    settle = 10 * DT if controller == "sta" else 2 * DT
    _agree(
        tr,
        theirs,
        t1,
        TOL_X[controller],
        settle,
        tol_c=1e-6 if controller != "sta" else None,
        controller=controller,
    )
    du = np.asarray(tr.u) - theirs["u"]
    if controller == "sta":
        # u = -k1 |s|^(1/2) sign(s) + v chatters with the step while sliding, and v carries
        # the first-order switching error: compare 50 ms means (measured up to 0.038)
        windows = du[:-1].reshape(-1, 100).mean(axis=1)
        assert np.max(np.abs(windows)) < 0.1, np.max(np.abs(windows))
        assert float(tr.summary.effort) == pytest.approx(theirs["effort"][-1], rel=1e-3, abs=1e-2)
    else:
        assert np.max(np.abs(du)) < 1e-5 * (1 + np.max(np.abs(theirs["u"]))), np.max(du)
        assert float(tr.summary.effort) == pytest.approx(theirs["effort"][-1], rel=1e-6)
    if x0 == [0.0, 0.0]:
        assert _status(tr) == "settled" and float(tr.summary.settling_time) == 0.0


LIMITED = [
    ("pid", {"kb": 0.0}, True),  # conditional integration
    ("pid", {"kb": 0.0}, False),
    ("pid", {"kb": 2.0}, True),  # back-calculation
    ("pid", {"kb": 2.0}, False),
    ("adrc", {}, True),
    ("adrc", {}, False),
    ("sta", {}, True),
    ("sta", {}, False),
]


@pytest.mark.parametrize("controller,gains,anti_windup", LIMITED)
def test_actuator_limit_matches_the_reference(controller, gains, anti_windup, x0=(2.5, -2.8)):
    """From a state where the limit binds (a second start, [1, 0.5], agreed to the same
    tolerances; one start per form keeps the slow tier short)."""
    d, p = _sets(controller, x0, **gains)
    t1, u_max = 6.0, 5.0
    tr, _ = _library(p, t1, DT, {"u_max": u_max, "anti_windup": anti_windup})
    # super-twisting: RK4 at dt / 4 (the reference's own error ~3e-4, a tenth of the library's)
    sub = 4 if controller == "sta" else None
    theirs = ref.simulate(d, t1, DT, u_max=u_max, anti_windup=anti_windup, rk4_substeps=sub)
    assert theirs["saturation_fraction"] > 0.05 and float(tr.summary.saturation_fraction) > 0.05
    assert float(np.max(np.abs(tr.u))) <= u_max
    switching = controller == "sta" or (controller == "pid" and anti_windup and not gains["kb"])
    tol = {"pid": TOL_X_SWITCHING_PID, "sta": TOL_X["sta"]}[controller] if switching else 1e-5
    settle = 10 * DT if switching else 2 * DT
    _agree(tr, theirs, t1, tol, settle)
    assert float(tr.summary.saturation_fraction) == pytest.approx(
        theirs["saturation_fraction"], abs=0.01
    )
    if switching:
        # the equations alone, with the library's own integrator: rounding only
        same = ref.simulate(d, t1, DT, u_max=u_max, anti_windup=anti_windup, rk4_substeps=1)
        np.testing.assert_allclose(np.asarray(tr.x), same["x"], rtol=0, atol=1e-9)
        key = SIGNAL[controller]
        np.testing.assert_allclose(np.asarray(tr.signals[key]), same[key], rtol=0, atol=1e-8)
        assert ref.settling(same, t1) == pytest.approx(
            (_status(tr), float(tr.summary.settling_time)), abs=1e-12
        )


def test_anti_windup_changes_the_saturated_loop():
    """Each anti-windup form acts (against the reference's own counterfactual)."""
    for controller, gains in [
        ("pid", {"kb": 0.0}),
        ("pid", {"kb": 2.0}),
        ("adrc", {}),
        ("sta", {}),
    ]:
        d, _ = _sets(controller, [2.5, -2.8], **gains)
        on = ref.simulate(d, 3.0, 1e-3, u_max=5.0, rk4_substeps=1)
        off = ref.simulate(d, 3.0, 1e-3, u_max=5.0, anti_windup=False, rk4_substeps=1)
        assert np.max(np.abs(on["x"] - off["x"])) > 1e-2, controller


# ---------------------------------------------------------------- the sampled-data loop


def _sampled_pair(controller, x0, knobs, t1=5.0, dt=1e-3, seed=3, **gains):
    d, p = _sets(controller, x0, **gains)
    tr, world = _library(p, t1, dt, knobs, seed=seed)
    m = round(knobs["control_period"] / dt)
    noise = _noise_rows(p, world, round(t1 / dt) // m) if knobs.get("noise") else None
    theirs = ref.simulate(
        d,
        t1,
        dt,
        u_max=knobs.get("u_max"),
        anti_windup=knobs.get("anti_windup", True),
        control_period=knobs["control_period"],
        noise=noise,
    )
    return d, tr, theirs, noise, m


@pytest.mark.parametrize(
    "controller,gains",
    [
        ("pid", {}),
        ("pid", {"kb": 2.0}),
        ("sta", {}),
        ("adrc", {}),
    ],
)
@pytest.mark.parametrize("x0", [[0.5, -1.5], [2.5, -2.8]])
def test_robust_arm_sampled_loop_matches_the_reference(controller, gains, x0):
    d, tr, theirs, noise, m = _sampled_pair(controller, x0, ROBUST_ARM, **gains)
    assert np.max(np.abs(noise)) > 1e-4  # the noise is there
    tc = ROBUST_ARM["control_period"]
    # per-period solve_ivp against m RK4 steps with u held: ~1e-11 (measured)
    _agree(tr, theirs, 5.0, 1e-8, tc + 1e-9, tol_c=1e-9, every=m, controller=controller)
    np.testing.assert_allclose(np.asarray(tr.u), theirs["u"], rtol=0, atol=1e-7)
    assert float(tr.summary.saturation_fraction) == pytest.approx(
        theirs["saturation_fraction"], abs=0.01
    )


@pytest.mark.parametrize("x0", [[0.5, -1.5], [2.5, -2.8]])
def test_adrc_sampled_loop_without_noise_is_the_exact_zero_order_hold(x0, monkeypatch):
    knobs = {"u_max": 20.0, "control_period": 0.01}
    d, tr, theirs, _, m = _sampled_pair("adrc", x0, knobs)
    _agree(tr, theirs, 5.0, 1e-8, 0.01 + 1e-9, tol_c=1e-9, every=m, controller="adrc")
    # an explicit Euler step of the observer would be far from the library
    monkeypatch.setattr(ref.ADRC, "euler", True)
    euler = ref.simulate(d, 5.0, 1e-3, u_max=20.0, control_period=0.01)
    zhat = np.asarray(tr.zhat)[::m]
    assert np.max(np.abs(zhat - euler["zhat"][::m])) > 0.1


def test_adrc_zero_order_hold_is_stable_where_euler_is_not(monkeypatch):
    """w_o Tc = 2.5: the Euler observer diverges, the ZOH one (and the library) does not."""
    knobs = {"u_max": 20.0, "control_period": 0.01}
    d, tr, theirs, _, m = _sampled_pair("adrc", [0.5, -1.5], knobs, t1=3.0, w_o=250.0)
    assert _status(tr) != "diverged" and theirs["diverged_at"] is None
    _agree(tr, theirs, 3.0, 1e-7, 0.01 + 1e-9, tol_c=1e-8, every=m, controller="adrc")
    monkeypatch.setattr(ref.ADRC, "euler", True)
    euler = ref.simulate(d, 3.0, 1e-3, u_max=20.0, control_period=0.01)
    assert euler["diverged_at"] is not None


def test_adrc_observer_step_with_noise_is_the_zero_order_hold():
    """Period by period, from the library's own zhat_j, sample y_j and u_j: the documented
    zhat_(j+1) = Ad zhat_j + Bd (u_a,j, y_1,j), Ad, Bd from scipy.linalg.expm."""
    d, tr, _, noise, m = _sampled_pair("adrc", [2.5, -2.8], ROBUST_ARM, t1=1.0)
    ctrl, act = ref.controller_for(d), ref.Actuator(ROBUST_ARM["u_max"])
    zhat, x, u = np.asarray(tr.zhat), np.asarray(tr.x), np.asarray(tr.u)
    saturated = 0
    for j in range(len(noise) - 1):
        y, c = x[j * m] + noise[j], zhat[j * m]
        u_c = ctrl.command(y, c)
        assert u[j * m] == pytest.approx(act.applied(u_c), rel=1e-12, abs=1e-12)
        saturated += act.saturated(u_c)
        step = ctrl.step(y, c, u_c, act.applied(u_c), act, ROBUST_ARM["control_period"])
        np.testing.assert_allclose(zhat[(j + 1) * m], step, rtol=1e-11, atol=1e-11)
    assert saturated > 0  # the observer was fed u_a != u_c at least once


def test_adrc_observer_starts_from_the_initial_state():
    """zhat(0) = (x_1(0), .., x_n(0), 0), noise-free, as the paper's observers start at
    phi(0) = x(0) (docs/baselines.md)."""
    d, tr, _, noise, _ = _sampled_pair("adrc", [0.5, -1.5], ROBUST_ARM, t1=0.1)
    assert np.max(np.abs(noise[0])) > 0
    expected = np.append(np.array(d["x0"]), 0.0)
    np.testing.assert_allclose(np.asarray(tr.zhat)[0], expected, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------- gradients


GRADIENT_CASES = [
    ("pid", [0.0, 0.0], None),
    ("pid", [0.5, -1.5], None),
    ("adrc", [0.0, 0.0], None),
    ("adrc", [0.5, -1.5], None),
    ("sta", [0.0, 0.0], None),  # s = 0 exactly
    ("sta", [1.0, -5.0], None),  # s = x2 + c1 x1 = 0 exactly, x != 0
    ("pid", [0.0, 0.0], {"u_max": 5.0, "control_period": 0.01, "noise": 1e-3}),
    ("adrc", [2.5, -2.8], {"u_max": 5.0, "control_period": 0.01, "noise": 1e-3}),
    ("sta", [1.0, -5.0], {"u_max": 5.0, "control_period": 0.01, "noise": 1e-3}),
]


GRADIENT_OPTIONS = SimOptions(t1=1.0, dt=1e-3)


def _gains_loss(gains, q, world, spec):
    """|x(t1)|_1 + effort of ``q`` with ``gains``: the set and its world are arguments, so
    the cases of one controller and scenario share one compiled program."""
    r = rollout(q.replace(gains=gains), GRADIENT_OPTIONS, save=True, scenario=spec, world=world)
    return jnp.sum(jnp.abs(r.trajectory.x[-1])) + r.summary.effort


@functools.cache
def _gains_programs(knobs: tuple):
    """(value and gradient, value) of :func:`_gains_loss`, jitted, one pair per scenario
    (its knobs as sorted items; () for none): the cases of one controller share them."""
    spec = ScenarioSpec("g", dict(knobs)) if knobs else None
    loss = functools.partial(_gains_loss, spec=spec)
    return jax.jit(jax.value_and_grad(loss)), jax.jit(loss)


@pytest.mark.parametrize("controller,x0,knobs", GRADIENT_CASES)
def test_gradients_with_respect_to_the_gains_are_finite(controller, x0, knobs):
    d, p = _sets(controller, x0)
    assert controller != "sta" or ref.controller_for(d).surface(x0) == 0.0
    spec = ScenarioSpec("g", knobs) if knobs else None
    q, world = fixed(spec, p, seed=1) if knobs else (p, None)
    value_and_grad, value_of = _gains_programs(tuple(sorted((knobs or {}).items())))
    value, grad = value_and_grad(q.gains, q, world)
    assert np.isfinite(float(value))
    g = {k: float(v) for k, v in grad.items()}
    assert set(g) == set(d["gains"])
    assert all(np.isfinite(v) for v in g.values()), g
    assert any(v != 0.0 for v in g.values()), g
    if knobs is None and controller != "sta" and x0 != [0.0, 0.0]:
        # a smooth loop: the gradient is the derivative (central differences)
        direction = {k: 0.01 * float(q.gains[k]) for k in q.gains}
        h = 1e-4
        plus = {k: q.gains[k] + h * direction[k] for k in q.gains}
        minus = {k: q.gains[k] - h * direction[k] for k in q.gains}
        fd = (float(value_of(plus, q, None)) - float(value_of(minus, q, None))) / (2 * h)
        assert sum(g[k] * direction[k] for k in g) == pytest.approx(fd, rel=1e-5)
