"""An independent numpy/scipy reference of the *scenario* semantics of docs/scenarios.md.

It extends the nominal reference (tests/reference.py, written from the paper's equations)
with what docs/scenarios.md calls a scenario: perturbed plant and disturbance constants,
an actuator limit U with anti-windup, sampled-data control with a zero-order hold, and
measurement noise (given here as an explicit array, not drawn from a key). Nothing here
imports fxt_jax; the controller's recursion (15)/(20)/(30)/(44)/(52) and the fuzzy basis
(12) are reused from reference.py (``reference.Loop.control``), the plant terms (1) are
rewritten here with the scenario's disturbance constants.

Integration differs from the library on purpose (so an agreement is a test of the
semantics, not of one integrator):

* continuous mode (no control period and no noise): plant and controller state are one ODE
  solved by ``solve_ivp`` (DOP853, tight tolerances) and sampled on the grid t_k = k dt,
  where the library uses RK4 at dt;
* sampled mode: per control period the plant alone is solved by ``solve_ivp`` with the
  input held (the library: m RK4 steps of dt), and the controller's state takes one
  explicit Euler step of Tc, as step 3 of the spec (the same arithmetic as the library).

Controller state layout (flat ``c``): [theta_hat_1 (l_1), ..., theta_hat_n (l_n),
Psi_hat (n), phi (n), chi_hat] -- reference.py's layout without x and the effort integral.

Readings of the spec this file makes (where the text leaves a choice; see also
``simulate_scenario``):

* t0 = 0; the grid is t_k = k dt, k = 0..N with N = round(t1 / dt).
* An explicit noise array (even all zeros) selects sampled-data control; with no control
  period it is Tc = dt ("noise alone implies Tc = dt").
* ``disturbance_scale`` (optional scenario key, default 1) multiplies the amplitudes the plant
  declares: d1_amp and d2_amp of the arm; the chain declares none, so it has no effect there.
* Divergence (docs/paper-notes.md: a non-finite state or |component| > 1e6; docs/scenarios.md:
  a non-finite commanded control) is reported at the first *grid* sample at which it holds;
  an escape found by the integrator between two grid samples is reported at the next one.
  The returned arrays hold the samples before that time only.
"""

from __future__ import annotations

import numpy as np
import reference
from scipy.integrate import solve_ivp

#: The arm's disturbance constants when a constants dict does not name them (the paper's).
ARM_DISTURBANCE_DEFAULTS = {"d1_amp": 0.1, "d2_amp": 1.0, "d2_omega": 0.01}
#: The disturbance amplitudes each plant declares (scaled by ``disturbance_scale``).
DECLARED_AMPLITUDES = {"one-link-arm": ("d1_amp", "d2_amp"), "third-order-chain": ()}
BLOWUP = 1e6
RTOL, ATOL = 1e-10, 1e-12


# --------------------------------------------------------------------------- plant


def scenario_constants(plant, constants, disturbance_scale=1.0):
    """The plant constants a scenario runs with (docs/scenarios.md, "Knobs").

    Fills the arm's disturbance constants with the paper's values where ``constants`` does
    not name them, then multiplies every declared disturbance amplitude by
    ``disturbance_scale`` (the factor a of the spec). Returns a new dict.
    """
    c = dict(constants)
    if plant == "one-link-arm":
        for key, value in ARM_DISTURBANCE_DEFAULTS.items():
            c.setdefault(key, value)
    for key in DECLARED_AMPLITUDES[plant]:
        c[key] = disturbance_scale * c[key]
    return c


def plant_terms(name, c, t, x):
    """(f(x) + d(t, x), input gain) of eq. (1), with the scenario's disturbance constants.

    one-link-arm: N q'' + M q' + m g L sin q = F with x1 = q, x2 = q';
    d_1 = d1_amp cos(x_1) sin(x_2), d_2 = d2_amp sin(d2_omega t) (docs/scenarios.md, "Knobs"),
    f_2 = -(M x_2 + m g L sin x_1) / N, input gain 1/N (docs/paper-notes.md, "Plant input gain").
    third-order-chain: as reference.plant_terms (constants a, k, e; unit input gain).
    """
    if name == "one-link-arm":
        f = [
            c["d1_amp"] * np.cos(x[0]) * np.sin(x[1]),
            -(c["M"] * x[1] + c["m"] * c["g"] * c["L"] * np.sin(x[0])) / c["N"]
            + c["d2_amp"] * np.sin(c["d2_omega"] * t),
        ]
        return np.array(f), 1.0 / c["N"]
    if name == "third-order-chain":
        return reference.plant_terms(name, c, t, x)
    raise KeyError(name)


def plant_rhs(name, c, t, x, u_a):
    """x' of eq. (1): x_i' = f_i + d_i + x_(i+1) (i < n), x_n' = f_n + d_n + g u_a."""
    fd, g = plant_terms(name, c, t, x)
    dx = fd.copy()
    dx[:-1] += x[1:]
    dx[-1] += g * u_a
    return dx


# ------------------------------------------------------------------- actuator


def saturate(u_c, u_max):
    """The applied control u_a = clip(u_c, -U, U) (docs/scenarios.md, "Saturation");
    U = None: u_c."""
    if u_max is None:
        return u_c
    return float(np.clip(u_c, -u_max, u_max))


def anti_windup_weight(u_c, u_max, anti_windup=True):
    """w = min(1, U / |u_c|), the fraction of the commanded control the actuator delivers.

    w = 1 without a limit, without anti-windup, and where |u_c| <= U (docs/scenarios.md,
    "Saturation and anti-windup").
    """
    if u_max is None or not anti_windup or abs(u_c) <= u_max:
        return 1.0
    return float(u_max / abs(u_c))


# ----------------------------------------------------------------- controller


def initial_controller_state(loop):
    """c(0): theta_hat = 0, Psi_hat = psi_hat0, phi = x0, chi_hat = chi_hat0 (paper-notes,
    open choices)."""
    return loop.initial()[loop.n : -1].copy()


def split_controller_state(loop, c):
    """(thetas (list of l_i arrays), Psi_hat (n), phi (n), chi_hat) of a flat controller state."""
    thetas, k = [], 0
    for li in loop.l:
        thetas.append(c[k : k + li])
        k += li
    n = loop.n
    return thetas, c[k : k + n], c[k + n : k + 2 * n], float(c[k + 2 * n])


def controller_output(loop, y, c):
    """The commanded control from a measurement y and controller state c.

    The backstepping recursion (15)/(20)/(30)/(44)/(52) with x replaced by y
    (docs/scenarios.md, sampled-data step 1), evaluated by ``reference.Loop.control``.
    Returns (u_c, varthetas, fuzzy bases varphi_i(y_1..y_i) (12), theta_hat_i^T varphi_i).
    """
    z = np.concatenate([np.asarray(y, float), c, [0.0]])
    return loop.control(z)


def controller_rates(loop, y, c, u_a, w, out):
    """c' at measurement y: the adaptive laws and the observer (docs/scenarios.md, step 3).

    theta_hat_i' = w sig^(2 - tau_(i+1))(vartheta_i) varphi_i - gamma_i theta_hat_i
        ((21)/(31)/(45)/(53), tau_j = 1 + (j - 1) b);
    chi_hat' = w ell sum_i vartheta_i^2 - mu psi chi_hat  (54);
    Psi_hat_i' = delta_i (y_i - phi_i),
    phi_i' = y_(i+1) + theta_hat_i^T varphi_i + Psi_hat_i + k_i (y_i - phi_i), y_(n+1) := u_a
        ((22)/(51), with the observer damping k_i of docs/paper-notes.md).
    ``out`` is ``controller_output(loop, y, c)``; w the anti-windup weight.
    """
    P, n = loop.P, loop.n
    _, v, bases, tphi = out
    thetas, psi_hat, phi, chi = split_controller_state(loop, c)
    y = np.asarray(y, float)
    dtheta = [
        w * reference.sig(v[i], 2 - (1 + (i + 1) * P["b"])) * bases[i] - P["gamma"][i] * thetas[i]
        for i in range(n)
    ]
    e = y - phi
    dpsi = np.array(P["delta"], float) * e
    ynext = np.append(y[1:], u_a)
    dphi = ynext + tphi + psi_hat + np.array(P["observer_damping"], float) * e
    dchi = w * P["ell"] * np.sum(v**2) - P["mu"] * P["psi"] * chi
    return np.concatenate([*dtheta, dpsi, dphi, [dchi]])


def applied(loop, y, c, scenario):
    """(u_c, u_a, w, controller_output) at measurement y and controller state c."""
    out = controller_output(loop, y, c)
    u_c = float(out[0])
    u_max = scenario.get("u_max")
    if not np.isfinite(u_c):
        return u_c, u_c, 1.0, out
    u_a = saturate(u_c, u_max)
    w = anti_windup_weight(u_c, u_max, scenario.get("anti_windup", True))
    return u_c, u_a, w, out


def out_of_bounds(*arrays, blowup=BLOWUP):
    """True where any value is non-finite or exceeds ``blowup`` in magnitude (paper-notes,
    divergence)."""
    for a in arrays:
        a = np.asarray(a, float)
        if not np.all(np.isfinite(a)) or np.any(np.abs(a) > blowup):
            return True
    return False


# ------------------------------------------------------------------ the modes


def _loop(p):
    return reference.Loop(p, p.get("plant_constants", {}))


def simulate_continuous(p, constants, scenario, t1, dt):
    """Continuous control (docs/scenarios.md): plant + controller state as one ODE.

    The controller sees the true state; the plant gets u_a; the last observer is fed u_a;
    the adaptive laws' driving terms carry w. State z = [x, c, effort], effort' = u_a^2.
    Solved by DOP853 (rtol 1e-10, atol 1e-12), output on the grid t_k = k dt; a terminal
    event stops it where a component of [x, c] leaves [-1e6, 1e6].
    """
    loop = _loop(p)
    n = loop.n
    N = int(round(t1 / dt))
    t_grid = np.arange(N + 1) * dt

    def rhs(t, z):
        x, c = z[:n], z[n:-1]
        u_c, u_a, w, out = applied(loop, x, c, scenario)
        if not np.isfinite(u_c):
            return np.full_like(z, np.nan)
        dx = plant_rhs(p["plant"], constants, t, x, u_a)
        dc = controller_rates(loop, x, c, u_a, w, out)
        return np.concatenate([dx, dc, [u_a**2]])

    def escape(t, z):
        m = np.max(np.abs(z[:-1]))
        return BLOWUP - m if np.isfinite(m) else -1.0

    escape.terminal = True
    z0 = np.concatenate([np.array(p["x0"], float), initial_controller_state(loop), [0.0]])
    sol = solve_ivp(
        rhs,
        (0.0, t_grid[-1]),
        z0,
        method="DOP853",
        t_eval=t_grid,
        rtol=RTOL,
        atol=ATOL,
        events=escape,
    )
    z = np.asarray(sol.y, float).reshape(len(z0), -1).T  # an empty list if no grid time was reached
    K = len(sol.t)
    # per-sample outputs and a post-check of every returned sample (non-finite u_c included)
    rows = []
    for k in range(K):
        x, c = z[k, :n], z[k, n:-1]
        u_c, u_a, w, _ = applied(loop, x, c, scenario)
        if out_of_bounds(x, c) or not np.isfinite(u_c):
            K = k
            break
        rows.append((u_c, u_a, w))
    if K < len(t_grid):
        diverged_at = float(t_grid[K])
    else:
        diverged_at = None
    escape_time = None
    if sol.status == 1 and len(sol.t_events[0]):
        escape_time = float(sol.t_events[0][0])
    elif sol.status == -1:
        # the solver gave up (step size underflow): read as a finite-time escape it could not
        # step over; escape_time is then the last grid time reached
        escape_time = float(sol.t[-1]) if len(sol.t) else 0.0
    z = z[:K]
    u_c, u_a, w = (np.array([r[j] for r in rows]) for j in range(3))
    return _package(
        loop,
        t_grid[:K],
        z[:, :n],
        z[:, n:-1],
        u_c,
        u_a,
        w,
        z[:, -1],
        diverged_at,
        scenario,
        t1,
        mode="continuous",
        control_period=None,
        escape_time=escape_time,
        solver_message=sol.message,
    )


def _integrate_period(name, constants, x, u_a, t_start, t_eval):
    """The plant alone over one control period with u = u_a held (docs/scenarios.md, step 2).

    DOP853 at rtol 1e-10, atol 1e-12 on [t_start, t_eval[-1]], x recorded at ``t_eval``
    (the dt grid inside the period; the disturbances see the running time). Returns
    (x at the grid times reached, escape time or None).
    """

    def escape(t, xx):
        m = np.max(np.abs(xx))
        return BLOWUP - m if np.isfinite(m) else -1.0

    escape.terminal = True
    sol = solve_ivp(
        lambda t, xx: plant_rhs(name, constants, t, xx, u_a),
        (t_start, t_eval[-1]),
        x,
        method="DOP853",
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
    # no grid time reached: solve_ivp returns y as an empty list
    return np.asarray(sol.y, float).reshape(len(x), -1).T, esc


def simulate_sampled(p, constants, scenario, t1, dt, control_period, noise):
    """Sampled-data control with zero-order hold (docs/scenarios.md, steps 1-3).

    For period j (t_j = j Tc, Tc = m dt): y_j = x(t_j) + nu_j; u_c,j from (y_j, c_j);
    u_a,j = clip(u_c,j, -U, U); the plant is solved over [t_j, t_j + Tc] with u_a,j held and
    recorded at every dt; then c_(j+1) = c_j + Tc c'(t_j; y_j, c_j, u_a,j) with weight w_j.
    At grid times inside period j the controller state is c_j and the control u_a,j. At
    the final time (a period boundary) the control is the one the controller computes from
    c_J and y_J = x(t1) + nu_J (nu_J = noise row J if the array has one, else 0). If t1 is
    not a period boundary the last period is cut short at t1 and the final control is the
    held one. Effort = sum over grid intervals of u_a^2 dt (exact for a held input).
    """
    loop = _loop(p)
    n = loop.n
    N = int(round(t1 / dt))
    m = int(round(control_period / dt))
    if m < 1 or abs(m * dt - control_period) > 1e-9 * max(1.0, control_period):
        raise ValueError(f"control_period {control_period} is not a whole multiple of dt {dt}")
    J = -(-N // m)  # periods, the last one possibly cut short at t1
    if noise is None:
        noise = np.zeros((J, n))
    noise = np.asarray(noise, float)
    if noise.ndim != 2 or noise.shape[1] != n or noise.shape[0] < J:
        raise ValueError(f"noise must have shape ({J}, {n}) (or one more row), not {noise.shape}")
    t_grid = np.arange(N + 1) * dt

    x = np.array(p["x0"], float)
    c = initial_controller_state(loop)
    xs, cs, ucs, uas, ws = [], [], [], [], []

    def keep(x_k, c_k, u_c, u_a, w):
        """One grid sample: state, controller state, commanded/applied control, weight."""
        xs.append(x_k.copy())
        cs.append(c_k.copy())
        ucs.append(u_c)
        uas.append(u_a)
        ws.append(w)

    diverged_at = escape_time = None
    samples = []
    for j in range(J):
        k0 = j * m
        y = x + noise[j]
        u_c, u_a, w, out = applied(loop, y, c, scenario)
        if out_of_bounds(x, c) or not np.isfinite(u_c):
            diverged_at = float(t_grid[k0])
            break
        samples.append(y)
        k1 = min(k0 + m, N)
        keep(x, c, u_c, u_a, w)
        x_in, esc = _integrate_period(
            p["plant"], constants, x, u_a, t_grid[k0], t_grid[k0 + 1 : k1 + 1]
        )
        for i, xi in enumerate(x_in):
            k = k0 + 1 + i
            if out_of_bounds(xi):
                diverged_at = float(t_grid[k])
                break
            if k < k1:  # interior grid sample of this period: held c and u
                keep(xi, c, u_c, u_a, w)
        if diverged_at is not None:
            break
        if esc is not None or len(x_in) < k1 - k0:
            escape_time = esc
            diverged_at = float(t_grid[k0 + 1 + len(x_in)])
            break
        x = x_in[-1]
        if k1 - k0 == m:  # a whole period: step 3, one explicit Euler step of Tc
            c = c + control_period * controller_rates(loop, y, c, u_a, w, out)
        else:  # cut short at t1: the final control is the held one
            if out_of_bounds(x):
                diverged_at = float(t_grid[N])
            else:
                keep(x, c, u_c, u_a, w)
            break
    else:
        # t1 is the boundary t_J: the control the controller computes there
        nu = noise[J] if noise.shape[0] > J else np.zeros(n)
        u_c, u_a, w, _ = applied(loop, x + nu, c, scenario)
        if out_of_bounds(x, c) or not np.isfinite(u_c):
            diverged_at = float(t_grid[N])
        else:
            keep(x, c, u_c, u_a, w)

    K = len(xs)
    uas_arr = np.array(uas, float)
    effort = np.concatenate([[0.0], np.cumsum(uas_arr[:-1] ** 2 * dt)]) if K else np.zeros(0)
    return _package(
        loop,
        t_grid[:K],
        np.array(xs).reshape(K, n),
        np.array(cs).reshape(K, -1),
        np.array(ucs, float),
        uas_arr,
        np.array(ws, float),
        effort,
        diverged_at,
        scenario,
        t1,
        mode="sampled",
        control_period=control_period,
        escape_time=escape_time,
        samples=np.array(samples).reshape(-1, n),
    )


def _package(
    loop, t, x, c, u_c, u_a, w, effort, diverged_at, scenario, t1, mode, control_period, **extra
):
    """The result dict: trajectories on the grid and the spec's two scenario metrics."""
    n = loop.n
    k = sum(loop.l)
    u_max = scenario.get("u_max")
    sat = float(np.mean(np.abs(u_c) > u_max)) if (u_max is not None and len(u_c)) else 0.0
    chat = float(np.sum(np.abs(np.diff(u_a))) / t1) if len(u_a) > 1 else 0.0
    res = {
        "t": t,
        "x": x,
        "u": u_a,
        "u_c": u_c,
        "w": w,
        "theta_hat": c[:, :k],
        "psi_hat": c[:, k : k + n],
        "phi": c[:, k + n : k + 2 * n],
        "chi_hat": c[:, k + 2 * n],
        "effort": effort,
        "diverged_at": diverged_at,
        "saturation_fraction": sat,
        "chattering": chat,
        "mode": mode,
        "control_period": control_period,
    }
    res.update(extra)
    return res


def simulate_scenario(p, constants, scenario, t1, dt, noise=None):
    """The closed loop of parameter dict ``p`` in a scenario (docs/scenarios.md, "Semantics").

    p: a parameter set in its JSON form (as reference.py reads it).
    constants: the plant constants (None: ``p["plant_constants"]``); the arm's missing
        disturbance constants take the paper's values.
    scenario: {"u_max": U or None, "anti_windup": bool (default True),
        "control_period": Tc or None, "disturbance_scale": a (optional, default 1)}.
    noise: None, or an array (number of control periods, n) added to the samples the
        controller sees (row j to sample j; one extra row, if given, to the final-time
        sample). Any noise array selects sampled-data control, with Tc = dt when no control
        period is given.

    Returns a dict with "t" (K,), "x" (K, n), "u" (applied control u_a at each grid time;
    sampled: the held value of the period the grid time starts, at t1 the control computed
    there), "u_c" (commanded), "w" (anti-windup weight), "theta_hat", "psi_hat", "phi",
    "chi_hat", "effort" (integral of u_a^2), "diverged_at" (None, or the first grid time
    with a non-finite value, |component| > 1e6 or a non-finite u_c; integration stops
    there and K counts the samples before it; otherwise K = N + 1), "saturation_fraction",
    "chattering", "mode", "control_period", "escape_time" (the integrator's event time).
    """
    constants = p.get("plant_constants", {}) if constants is None else constants
    constants = scenario_constants(p["plant"], constants, scenario.get("disturbance_scale", 1.0))
    scenario = dict(scenario)
    if scenario.get("u_max") is not None and not np.isfinite(scenario["u_max"]):
        scenario["u_max"] = None
    tc = scenario.get("control_period")
    if tc is None and noise is None:
        return simulate_continuous(p, constants, scenario, t1, dt)
    return simulate_sampled(p, constants, scenario, t1, dt, dt if tc is None else tc, noise)


def settling(ref, t1, eps=0.02):
    """(status, settling time) with the definitions of reference.settling (paper-notes,
    settling band).

    "diverged" (time t1) when ``ref["diverged_at"]`` is set; otherwise the first grid time
    after the last sample with max_i |x_i| > eps ("settled"), 0 if there is none, and
    ("not_settled", t1) when the last sample is outside the band.
    """
    return reference.settling(ref, t1, eps)
