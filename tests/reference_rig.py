"""An independent numpy/scipy reference of the *rig* knobs of the sampled-data loop.

It extends the sampled-data loop with zero-order hold of ``reference_scenarios`` (the
paper's laws) and of ``reference_baselines`` (pid, adrc, sta) with three knobs of a real
control rig:

* ``delay`` d (whole control periods, integer >= 0, default 0): the control computed from
  the sample at t_j acts on [t_(j+d), t_(j+d+1)); before t_d the acting control is 0;
* ``quantization`` q (per state component, 0 = none; a scalar or one value per state): the
  controller sees y_i = q_i round((x_i + nu_i) / q_i) (q_i > 0), x_i + nu_i (q_i = 0);
* ``actuator_lag`` tau (seconds, 0 = none): the plant sees u_lag with
  u_lag' = (u_held - u_lag) / tau, u_lag(0) = 0, where u_held is the acting control
  (after the limit and the delay); tau = 0: the plant sees u_held.

Nothing here imports fxt_jax, and nothing was written from its code: only from the text
of the brief, docs/scenarios.md, docs/baselines.md, docs/paper-notes.md and the two
existing references, whose pieces are reused (``reference_scenarios.applied``,
``controller_rates``, ``_integrate_period``, ``_package``; ``reference_baselines``'s
controllers, ``Actuator`` and ``advance``). The controllers and their one-period updates
are therefore exactly theirs; what is new is the loop around them.

Integration, deliberately not the library's RK4: per control period the plant (with the
lag state u_lag and the integral of u_lag^2 appended when tau > 0) is solved by
``solve_ivp`` with the acting control held, at rtol 1e-10, atol 1e-12, recorded on the
dt grid; DOP853, or LSODA where the lag is stiff (period / tau > ``STIFF_RATIO`` = 100;
Radau at these tolerances was ten times slower). With
tau = 0 the plant alone is solved by exactly the calls of the existing references, so that
with all three knobs at their defaults the results are theirs bit for bit.

Sampled loop, period j (t_j = j Tc, Tc = m dt), controller state c_j, plant state x(t_j):

1. y_j = Q(x(t_j) + nu_j) (Q the quantizer, nu_j noise row j);
2. the command u_c,j from (y_j, c_j) (the controller's law), u_a,j = clip(u_c,j, -U, U),
   w_j = min(1, U / |u_c,j|) (anti-windup on; else 1); (u_c,j, u_a,j, w_j) is *sent*;
3. the acting control of period j is the one sent at j - d: u_held = u_a,(j-d),
   with (u_c, w) = (u_c,(j-d), w_(j-d)); for j < d it is u_held = 0, u_c = 0, w = 1;
4. the plant is solved over [t_j, t_(j+1)] with u_held held (through the lag if tau > 0);
5. the controller's state takes its one-period update with the *acting* control:
   paper's laws c_(j+1) = c_j + Tc c'(y_j, c_j; u_held, w_held) (the observer's
   y_(n+1) := u_held, the adaptive laws' driving terms times w_held, the bases,
   varthetas and theta^T varphi those of (y_j, c_j)); baselines
   ``reference_baselines.advance(ctrl, y_j, c_j, u_c_held, u_held, act, Tc)``.

Readings of the spec this file makes (where the text leaves a choice):

* Everything not named here is as reference_scenarios.simulate_sampled /
  reference_baselines.simulate_sampled read it (their "Readings of the spec"): t0 = 0, the
  grid t_k = k dt, N = round(t1 / dt); at grid times inside period j the stored controller
  state is c_j; the final-time sample at a period boundary t_J = t1 carries the control
  the controller computes there from y_J = Q(x(t1) + nu_J) (nu_J = noise row J if given,
  else 0); the paper's loop cuts a last period short at t1 (then the final sample repeats
  that period's values), the baselines' refuse t1 that is not a whole number of periods;
  divergence (a non-finite or |component| > 1e6 plant/controller state, or a non-finite
  command at an instant) and the returned samples exactly as there. The baseline loop, as
  its reference, does not check the grid samples inside a period (only the state at the
  period's end); where its solver stops short this file keeps the samples it has and
  reports divergence (the reference would raise IndexError there).
* Delay, the baselines' updates: the anti-windup quantities that belong to the sent control
  are its command u_c and applied value u_a, so PID's conditional integration /
  back-calculation, ADRC's observer input (u_a with anti-windup, u_c without) and STA's
  conditional integration all use (u_c,(j-d), u_a,(j-d)), (0, 0) for j < d. The sampled
  y_j (and STA's s of y_j) are the current ones.
* Delay, what the result calls "u": "u", "u_c" and "w" are, as before, the *sent* control
  of the period a grid sample lies in (computed at that period's instant); "u_held",
  "u_c_held", "w_held" are the acting one; "u_lag" is the lag state (= u_held for tau = 0).
  At the final-time sample t_J, "u_held" is the control that would act from t_J on
  (sent at J - d; 0 if J < d) and "u_lag" the lag state at t_J.
* Delay must be a whole number >= 0 (2.0 is accepted as 2); the commands not yet applied
  at t1 are simply dropped.
* Quantization uses numpy's round-half-to-even (``np.round``): 0.5 q -> 0, 1.5 q -> 2 q.
  It applies to every sample the controller sees, the final-time one too, after the noise;
  it does not apply to the controllers' initial states, which are built from the noise-free,
  unquantized x0 as in the existing references (phi(0) = x0; ADRC's zhat(0) = (x0, 0)).
  q is a scalar (every component) or one value per state, each finite and >= 0.
* Lag: u_lag starts at 0 whatever the first command; it is part of the plant's ODE in each
  period (solve_ivp, not the closed form), and is continuous across periods. It is not a
  component of the divergence check (the check stays that of the existing references:
  plant and controller states; u_lag can only grow past 1e6 where the commands do).
* Effort, reported twice: "effort_held" = integral of u_held^2 (exact sum u_held^2 dt over
  the grid intervals, the input being held on each) and "effort_lag" = integral of u_lag^2
  (integrated with the plant when tau > 0; = effort_held when tau = 0); "effort" is
  "effort_held" (with the defaults it is the existing references' "effort"), all
  cumulative at each grid sample. "peak_u_held", "peak_u_lag" are max |.| over the
  returned grid samples (exact for u_lag: inside a period it moves monotonically towards the
  held value, so its extremes are at period boundaries, which are grid samples). With the
  defaults these are max |u|.
* Saturation and chattering: "saturation_fraction" and "chattering" exactly as in
  reference_scenarios (|u_c| > U of the *sent* command; total variation of "u" per second);
  "saturation_fraction_held" (of "u_c_held", the zeros before t_d unsaturated),
  "chattering_held" and "chattering_lag" (total variation of u_held, u_lag over the grid
  samples, per second) are added. With the defaults the three agree.
* The paper's-law entry point requires a control period (a "control_period" of None is
  refused rather than read as continuous control or Tc = dt).
"""

from __future__ import annotations

import math

import numpy as np
import reference_baselines as rb
import reference_scenarios as rs
from scipy.integrate import solve_ivp

BLOWUP = rs.BLOWUP
RTOL, ATOL = rs.RTOL, rs.ATOL
#: period / tau above which the period's ODE (plant + lag) is solved by STIFF_METHOD, not DOP853
STIFF_RATIO = 100.0
STIFF_METHOD = "LSODA"


# ----------------------------------------------------------------------------- knobs


def check_delay(delay):
    """The delay d as an int (whole control periods >= 0); anything else is refused."""
    d = float(delay)
    if not np.isfinite(d) or d < 0 or d != math.floor(d):
        raise ValueError(f"delay must be a whole number of control periods >= 0, not {delay!r}")
    return int(d)


def quantization_vector(q, n):
    """q as an array of n values (a scalar is broadcast); each finite and >= 0."""
    q = np.asarray(0.0 if q is None else q, float)
    if q.ndim == 0:
        q = np.full(n, float(q))
    if q.shape != (n,) or not np.all(np.isfinite(q)) or np.any(q < 0):
        raise ValueError(f"quantization must be a scalar or {n} values, each >= 0, not {q!r}")
    return q


def quantize(v, q):
    """y_i = q_i round(v_i / q_i) for q_i > 0 (numpy's round-half-to-even), v_i for q_i = 0."""
    v = np.asarray(v, float)
    q = np.broadcast_to(np.asarray(q, float), v.shape)
    out = v.copy()
    on = q > 0
    out[on] = q[on] * np.round(v[on] / q[on])
    return out


def check_lag(tau):
    tau = float(0.0 if tau is None else tau)
    if not np.isfinite(tau) or tau < 0:
        raise ValueError(f"actuator_lag must be a time >= 0, not {tau!r}")
    return tau


# ------------------------------------------------------------------------ one period


def integrate_period_lag(name, constants, x, u_lag, e_lag, u_held, tau, t_start, t_eval):
    """Plant + lag over one control period with the acting control ``u_held`` held.

    z = [x, u_lag, e_lag]: x' = plant_rhs(x, u_lag), u_lag' = (u_held - u_lag) / tau,
    e_lag' = u_lag^2; solve_ivp on [t_start, t_eval[-1]] (DOP853, or LSODA where
    (t_eval[-1] - t_start) / tau > STIFF_RATIO), rtol 1e-10, atol 1e-12, a terminal event
    where a plant component leaves [-1e6, 1e6]. Returns (z at the grid times reached
    (rows), escape time or None), as reference_scenarios._integrate_period.
    """
    n = len(x)

    def rhs(t, z):
        dx = rs.plant_rhs(name, constants, t, z[:n], z[n])
        return np.concatenate([dx, [(u_held - z[n]) / tau, z[n] ** 2]])

    def escape(t, z):
        m = np.max(np.abs(z[:n]))
        return BLOWUP - m if np.isfinite(m) else -1.0

    escape.terminal = True
    stiff = (t_eval[-1] - t_start) / tau > STIFF_RATIO
    z0 = np.concatenate([np.asarray(x, float), [u_lag, e_lag]])
    sol = solve_ivp(
        rhs,
        (t_start, t_eval[-1]),
        z0,
        method=STIFF_METHOD if stiff else "DOP853",
        t_eval=t_eval,
        rtol=RTOL,
        atol=ATOL,
        events=escape,
    )
    esc = None
    if sol.status == 1 and len(sol.t_events[0]):
        esc = float(sol.t_events[0][0])
    elif sol.status == -1:
        esc = float(sol.t[-1]) if len(sol.t) else t_start
    return np.asarray(sol.y, float).reshape(len(z0), -1).T, esc


def _period(name, constants, x, u_lag, e_lag, u_held, tau, t_start, t_eval):
    """(x rows, u_lag rows, e_lag rows or None, escape) over one period; tau = 0 is exactly
    reference_scenarios._integrate_period (u_lag = u_held, e_lag summed afterwards)."""
    if tau == 0.0:
        x_in, esc = rs._integrate_period(name, constants, x, u_held, t_start, t_eval)
        return x_in, np.full(len(x_in), u_held), None, esc
    z, esc = integrate_period_lag(name, constants, x, u_lag, e_lag, u_held, tau, t_start, t_eval)
    n = len(x)
    return z[:, :n], z[:, n], z[:, n + 1], esc


def _cumulative(u, dt):
    """The integral of a grid-held signal at each grid sample: 0, u_0^2 dt, ..."""
    u = np.asarray(u, float)
    return np.concatenate([[0.0], np.cumsum(u[:-1] ** 2 * dt)]) if len(u) else np.zeros(0)


def _rig_metrics(u_held, u_c_held, u_lag, e_lag, tau, dt, t1, u_max):
    """The added outputs: efforts, peaks, saturation of the acting command, chattering."""
    u_held, u_lag = np.asarray(u_held, float), np.asarray(u_lag, float)
    effort_held = _cumulative(u_held, dt)
    effort_lag = effort_held.copy() if tau == 0.0 else np.asarray(e_lag, float)
    K = len(u_held)
    tv = lambda u: float(np.sum(np.abs(np.diff(u))) / t1) if len(u) > 1 else 0.0  # noqa: E731
    return {
        "effort_held": effort_held,
        "effort_lag": effort_lag,
        "peak_u_held": float(np.max(np.abs(u_held))) if K else 0.0,
        "peak_u_lag": float(np.max(np.abs(u_lag))) if K else 0.0,
        "saturation_fraction_held": (
            float(np.mean(np.abs(np.asarray(u_c_held)) > u_max))
            if (u_max is not None and K)
            else 0.0
        ),
        "chattering_held": tv(u_held),
        "chattering_lag": tv(u_lag),
    }


# ------------------------------------------------------------------- the paper's laws


def simulate_rig(p, constants, scenario, t1, dt, noise=None):
    """The paper's closed loop in the sampled-data rig (see the module docstring).

    p: a parameter set in its JSON form (as reference_scenarios takes it).
    constants: plant constants (None: ``p["plant_constants"]``); the arm's missing
        disturbance constants take the paper's values, the declared amplitudes are scaled
        by ``scenario["disturbance_scale"]`` (reference_scenarios.scenario_constants).
    scenario: {"u_max": U or None, "anti_windup": bool (default True),
        "control_period": Tc (required, a whole multiple of dt), "disturbance_scale": a
        (default 1), "delay": d (default 0), "quantization": q (scalar or per state,
        default 0), "actuator_lag": tau (default 0)}.
    noise: None (zeros) or an array (J, n) or (J + 1, n), J the number of control periods,
        row j added to sample j (before quantization), row J to the final-time sample.

    Returns reference_scenarios.simulate_scenario's dict ("t", "x", "u", "u_c", "w",
    "theta_hat", "psi_hat", "phi", "chi_hat", "effort", "diverged_at",
    "saturation_fraction", "chattering", "mode", "control_period", "escape_time",
    "samples") plus "u_held", "u_c_held", "w_held", "u_lag" (per grid sample),
    "effort_held", "effort_lag" (cumulative), "peak_u_held", "peak_u_lag",
    "saturation_fraction_held", "chattering_held", "chattering_lag", "delay",
    "quantization", "actuator_lag".
    """
    constants = p.get("plant_constants", {}) if constants is None else constants
    constants = rs.scenario_constants(p["plant"], constants, scenario.get("disturbance_scale", 1.0))
    scenario = dict(scenario)
    if scenario.get("u_max") is not None and not np.isfinite(scenario["u_max"]):
        scenario["u_max"] = None
    tc = scenario.get("control_period")
    if tc is None:
        raise ValueError("simulate_rig needs a control_period (the rig is sampled-data control)")
    return _simulate_rig_sampled(p, constants, scenario, t1, dt, float(tc), noise)


def _simulate_rig_sampled(p, constants, scenario, t1, dt, control_period, noise):
    loop = rs._loop(p)
    n = loop.n
    d = check_delay(scenario.get("delay", 0))
    q = quantization_vector(scenario.get("quantization", 0.0), n)
    tau = check_lag(scenario.get("actuator_lag", 0.0))
    N = int(round(t1 / dt))
    m = int(round(control_period / dt))
    if m < 1 or abs(m * dt - control_period) > 1e-9 * max(1.0, control_period):
        raise ValueError(f"control_period {control_period} is not a whole multiple of dt {dt}")
    J = -(-N // m)
    if noise is None:
        noise = np.zeros((J, n))
    noise = np.asarray(noise, float)
    if noise.ndim != 2 or noise.shape[1] != n or noise.shape[0] < J:
        raise ValueError(f"noise must have shape ({J}, {n}) (or one more row), not {noise.shape}")
    t_grid = np.arange(N + 1) * dt

    x = np.array(p["x0"], float)
    c = rs.initial_controller_state(loop)
    u_lag, e_lag = 0.0, 0.0
    sent = []  # (u_c, u_a, w) computed at each instant
    cols = {
        k: []
        for k in ("x", "c", "u_c", "u_a", "w", "u_held", "u_c_held", "w_held", "u_lag", "e_lag")
    }

    def acting(j):
        """(u_c, u_a, w) of the control acting in period j: sent at j - d, zero before t_d."""
        return sent[j - d] if j >= d else (0.0, 0.0, 1.0)

    def keep(x_k, c_k, cmd, act, ul, el):
        if tau == 0.0:  # no lag: the plant sees the acting control
            ul, el = act[1], None
        for key, v in zip(
            cols, (x_k.copy(), c_k.copy(), *cmd, act[1], act[0], act[2], ul, el), strict=True
        ):
            cols[key].append(v)

    diverged_at = escape_time = None
    samples = []
    for j in range(J):
        k0 = j * m
        y = quantize(x + noise[j], q)
        u_c, u_a, w, out = rs.applied(loop, y, c, scenario)
        if rs.out_of_bounds(x, c) or not np.isfinite(u_c):
            diverged_at = float(t_grid[k0])
            break
        samples.append(y)
        sent.append((u_c, u_a, w))
        act = acting(j)
        cmd = (u_c, u_a, w)
        k1 = min(k0 + m, N)
        keep(x, c, cmd, act, u_lag, e_lag)
        x_in, ul_in, el_in, esc = _period(
            p["plant"], constants, x, u_lag, e_lag, act[1], tau, t_grid[k0], t_grid[k0 + 1 : k1 + 1]
        )
        for i, xi in enumerate(x_in):
            k = k0 + 1 + i
            if rs.out_of_bounds(xi):
                diverged_at = float(t_grid[k])
                break
            if k < k1:
                keep(xi, c, cmd, act, ul_in[i], None if el_in is None else el_in[i])
        if diverged_at is not None:
            break
        if esc is not None or len(x_in) < k1 - k0:
            escape_time = esc
            diverged_at = float(t_grid[k0 + 1 + len(x_in)])
            break
        x = x_in[-1]
        u_lag = float(ul_in[-1]) if tau > 0 else 0.0
        e_lag = float(el_in[-1]) if tau > 0 else 0.0
        if k1 - k0 == m:
            c = c + control_period * rs.controller_rates(loop, y, c, act[1], act[2], out)
        else:
            if rs.out_of_bounds(x):
                diverged_at = float(t_grid[N])
            else:
                keep(x, c, cmd, act, u_lag, e_lag)
            break
    else:
        nu = noise[J] if noise.shape[0] > J else np.zeros(n)
        y = quantize(x + nu, q)
        u_c, u_a, w, _ = rs.applied(loop, y, c, scenario)
        if rs.out_of_bounds(x, c) or not np.isfinite(u_c):
            diverged_at = float(t_grid[N])
        else:
            sent.append((u_c, u_a, w))
            act = acting(J)
            keep(x, c, (u_c, u_a, w), act, u_lag, e_lag)

    K = len(cols["x"])
    u_held = np.array(cols["u_held"], float)
    effort = _cumulative(u_held, dt)
    res = rs._package(
        loop,
        t_grid[:K],
        np.array(cols["x"]).reshape(K, n),
        np.array(cols["c"]).reshape(K, -1),
        np.array(cols["u_c"], float),
        np.array(cols["u_a"], float),
        np.array(cols["w"], float),
        effort,
        diverged_at,
        scenario,
        t1,
        mode="sampled",
        control_period=control_period,
        escape_time=escape_time,
        samples=np.array(samples).reshape(-1, n),
    )
    res.update(
        u_held=u_held,
        u_c_held=np.array(cols["u_c_held"], float),
        w_held=np.array(cols["w_held"], float),
        u_lag=np.array(cols["u_lag"], float),
        delay=d,
        quantization=q,
        actuator_lag=tau,
    )
    res.update(
        _rig_metrics(
            u_held, res["u_c_held"], res["u_lag"], cols["e_lag"], tau, dt, t1, scenario.get("u_max")
        )
    )
    return res


# ------------------------------------------------------------------------ baselines


def simulate_rig_baseline(
    d,
    constants,
    act,
    t1,
    dt,
    control_period,
    noise=None,
    delay=0,
    quantization=0.0,
    actuator_lag=0.0,
):
    """A baseline's (pid, adrc, sta) sampled-data loop in the rig; mirrors
    ``reference_baselines.simulate_sampled(d, constants, act, t1, dt, control_period, noise)``.

    d: the baseline parameter dict (JSON form); constants: the plant constants as
    ``reference_baselines._constants`` returns them (defaults filled, amplitudes scaled);
    act: a ``reference_baselines.Actuator``; control_period: Tc (t1 must be a whole number
    of periods); noise: None or (J + 1, n) (row j to sample j, a missing row J is 0).
    Returns reference_baselines.simulate_sampled's dict ("t", "x", "c", "u_c", "u", "effort",
    "diverged_at", the controller's signals, "saturation_fraction", "samples" (y_j, u_c,j,
    u_a,j)) plus "u_held", "u_c_held", "u_lag", the efforts, peaks, "saturation_fraction_held",
    "chattering", "chattering_held", "chattering_lag" (as ``simulate_rig``).
    """
    ctrl = rb.controller_for(d)
    n = len(d["x0"])
    dly = check_delay(delay)
    q = quantization_vector(quantization, n)
    tau = check_lag(actuator_lag)
    N = int(round(t1 / dt))
    m = int(round(control_period / dt))
    if m < 1 or N % m:
        raise ValueError("t1 must be a whole number of control periods, each a multiple of dt")
    J = N // m
    noise = np.zeros((J + 1, n)) if noise is None else np.asarray(noise, float)
    tc = m * dt
    t_grid = np.arange(N + 1) * dt
    x = np.array(d["x0"], float)
    c = ctrl.initial(x)
    u_lag, e_lag = 0.0, 0.0
    rows, extra, samples, sent = [], [], [], []

    def effort_next():
        """The integral of u_held^2 at the next grid time (u_held held over each dt)."""
        return rows[-1][4] + extra[-1][0] ** 2 * dt if rows else 0.0

    for j in range(J + 1):
        y = quantize(x + (noise[j] if j < len(noise) else 0.0), q)
        u_c = ctrl.command(y, c)
        if rb._out_of_bounds(x, c) or not np.isfinite(u_c):
            break
        u_a = act.applied(u_c)
        signals = ctrl.signals(y, c)
        samples.append((y, u_c, u_a))
        sent.append((u_c, u_a))
        uc_h, u_h = sent[j - dly] if j >= dly else (0.0, 0.0)
        if j == J:
            rows.append((x, c, u_c, u_a, effort_next(), signals))
            extra.append((u_h, uc_h, u_h if tau == 0 else u_lag, e_lag))
            break
        k0 = j * m
        if tau == 0.0:
            sol = solve_ivp(
                lambda t, xx, u=u_h: rs.plant_rhs(d["plant"], constants, t, xx, u),
                (t_grid[k0], t_grid[k0 + m]),
                x,
                method="DOP853",
                t_eval=t_grid[k0 : k0 + m + 1],
                rtol=RTOL,
                atol=ATOL,
            )
            xs = sol.y.T
            uls, els = np.full(len(xs), u_h), np.zeros(len(xs))
        else:
            z, _ = integrate_period_lag(
                d["plant"],
                constants,
                x,
                u_lag,
                e_lag,
                u_h,
                tau,
                t_grid[k0],
                t_grid[k0 : k0 + m + 1],
            )
            xs, uls, els = z[:, :n], z[:, n], z[:, n + 1]
        for i in range(min(m, len(xs))):
            rows.append((xs[i], c, u_c, u_a, effort_next(), signals))
            extra.append((u_h, uc_h, uls[i], els[i]))
        if len(xs) < m + 1:
            break
        x = xs[m]
        u_lag, e_lag = float(uls[m]), float(els[m])
        if rb._out_of_bounds(x):
            break
        c = rb.advance(ctrl, y, c, uc_h, u_h, act, tc)
    out = rb._package(ctrl, t_grid, rows, act, t1, diverged=len(rows) < N + 1)
    out["samples"] = samples
    u_held = np.array([e[0] for e in extra], float)
    u_c_held = np.array([e[1] for e in extra], float)
    u_lag_arr = np.array([e[2] for e in extra], float)
    u = out["u"]
    out["chattering"] = float(np.sum(np.abs(np.diff(u))) / t1) if len(u) > 1 else 0.0
    out.update(u_held=u_held, u_c_held=u_c_held, u_lag=u_lag_arr)
    out.update(delay=dly, quantization=q, actuator_lag=tau)
    out.update(
        _rig_metrics(u_held, u_c_held, u_lag_arr, [e[3] for e in extra], tau, dt, t1, act.u_max)
    )
    return out


def simulate_baseline(
    d,
    t1,
    dt,
    control_period,
    u_max=None,
    anti_windup=True,
    noise=None,
    constants=None,
    disturbance_scale=1.0,
    delay=0,
    quantization=0.0,
    actuator_lag=0.0,
):
    """``simulate_rig_baseline`` with the keyword interface of ``reference_baselines.simulate``
    (sampled-data only: a control period is required)."""
    if control_period is None:
        raise ValueError("the rig is sampled-data control: give a control_period")
    act = rb.Actuator(u_max, anti_windup)
    constants = rb._constants(d, constants, disturbance_scale)
    return simulate_rig_baseline(
        d, constants, act, t1, dt, control_period, noise, delay, quantization, actuator_lag
    )


def settling(ref, t1, eps=0.02):
    """(status, settling time): reference.settling's definitions (last exit from the band)."""
    return rs.settling(ref, t1, eps)
