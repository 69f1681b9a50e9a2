"""An independent numpy/scipy reference of the baseline controllers of docs/baselines.md.

Written from the text of docs/baselines.md ("Equations", "In the loop", "Default gains") and
docs/scenarios.md ("Semantics") only, without reading the library's controllers: PID with
conditional integration or back-calculation, linear ADRC (an extended state observer of order
n + 1 on y_1) and super-twisting, in the continuous and the sampled-data loop, under an
actuator limit and measurement noise (given here as an explicit array). Nothing here imports
fxt_jax. The plant terms (1) are those of ``reference_scenarios`` (the arm's drift,
disturbances and input gain 1/N) and settling is ``reference.settling``.

Integration differs from the library on purpose, as in ``reference_scenarios``:

* continuous loop: plant, controller state and effort integral as one ODE, ``solve_ivp``
  (DOP853, rtol 1e-10, atol 1e-12), sampled on the grid t_k = k dt (the library: RK4 at dt).
  Super-twisting is the exception (``simulate_continuous``): its v' = -k2 sign(s) switches
  at every crossing of s = 0 and the loop slides on s = 0 in finite time, which an adaptive
  solver cannot step over, so it is integrated by classical RK4 at a sub-step of dt / 8 (the
  same switching rule, evaluated at every stage);
* sampled-data loop: per control period the plant alone by ``solve_ivp`` with u_a held,
  then the controller's state takes one explicit Euler step of Tc (pid, sta) or the exact
  zero-order-hold step of its linear observer (adrc), [[Ad, Bd], [0, I]] =
  expm([[M, G], [0, 0]] Tc) by ``scipy.linalg.expm``.

Readings of the text this file makes:

* "with anti-windup" = a limit is set and anti-windup is on; "saturated" = |u_c| > U (never
  without a limit). Without anti-windup (or without a limit) PID integrates y_1, ADRC's
  observer is fed u_c, and STA's v' = -k2 sign(s), whatever kb is.
* PID with anti-windup and kb > 0 uses back-calculation at every instant (u_a - u_c vanishes
  while not saturated); kb = 0 conditional integration.
* PID gains for order n: k_1 = kp, k_2 = kd, k_(j+1) = kd<j> for j >= 2; STA gains c_1 ..
  c_(n-1) are named c1, c2, ...
* Sampled-data loop, as reference_scenarios.simulate_sampled: at grid times inside period j
  the stored controller state is c_j and the control u_a,j; at t1 (a period boundary) the
  state is c_J and the control is computed from y_J = x(t1) + noise row J (0 if absent).
  The stored s of STA is that of the period's sample y_j.
"""

from __future__ import annotations

import math

import numpy as np
import reference
import reference_scenarios as rs
from scipy.integrate import solve_ivp
from scipy.linalg import expm

BLOWUP = 1e6
RTOL, ATOL = 1e-10, 1e-12
STA_SUBSTEPS = 8


# ------------------------------------------------------------------------- actuator


class Actuator:
    """The actuator limit U (None: none) and the anti-windup switch."""

    def __init__(self, u_max=None, anti_windup=True):
        self.u_max = None if u_max is None or not np.isfinite(u_max) else float(u_max)
        self.anti_windup = bool(anti_windup)

    @property
    def with_anti_windup(self):
        """docs/baselines.md: a limit is set and anti-windup is not switched off."""
        return self.u_max is not None and self.anti_windup

    def applied(self, u_c):
        return rs.saturate(u_c, self.u_max)

    def saturated(self, u_c):
        return self.u_max is not None and abs(u_c) > self.u_max


# ------------------------------------------------------------------------- controllers


class PID:
    """u_c = -(ki z + k_1 y_1 + ... + k_n y_n), z' = y_1 (with conditional integration or
    back-calculation under anti-windup), z(0) = 0."""

    name = "pid"
    euler = True

    def __init__(self, gains, n):
        names = ["kp", "kd"] + [f"kd{j}" for j in range(2, n)]
        self.k = np.array([float(gains[k]) for k in names[:n]])
        self.ki, self.kb = float(gains["ki"]), float(gains.get("kb", 0.0))
        self.n = n

    def initial(self, y0):
        return np.zeros(1)

    def command(self, y, c):
        return -(self.ki * c[0] + float(self.k @ np.asarray(y, float)))

    def rates(self, y, c, u_c, u_a, act):
        y1 = float(y[0])
        if not act.with_anti_windup:
            return np.array([y1])
        if self.kb > 0:
            return np.array([y1 - (self.kb / self.ki) * (u_a - u_c)])
        if act.saturated(u_c) and y1 * u_c < 0:
            return np.array([0.0])
        return np.array([y1])

    def signals(self, y, c):
        return {"z": float(c[0])}


class ADRC:
    """Linear ADRC: zhat' = M zhat + G (u_o, y_1), u_c = (-(k . zhat_1..n) - zhat_(n+1)) / b0."""

    name = "adrc"
    euler = False

    def __init__(self, gains, n):
        w_c, w_o, self.b0 = float(gains["w_c"]), float(gains["w_o"]), float(gains["b0"])
        self.n = n
        self.l = np.array([math.comb(n + 1, i) * w_o**i for i in range(1, n + 2)])
        self.k = np.array([math.comb(n, i - 1) * w_c ** (n - i + 1) for i in range(1, n + 1)])
        A = np.diag(np.ones(n), 1)  # the chain of n + 1 integrators
        e1 = np.zeros(n + 1)
        e1[0] = 1.0
        self.M = A - np.outer(self.l, e1)
        en = np.zeros(n + 1)
        en[n - 1] = 1.0
        self.G = np.column_stack([self.b0 * en, self.l])
        self._zoh = {}

    def initial(self, y0):
        return np.append(np.asarray(y0, float), 0.0)

    def command(self, y, c):
        return (-float(self.k @ c[: self.n]) - float(c[self.n])) / self.b0

    def observer_input(self, y, u_c, u_a, act):
        return np.array([u_a if act.with_anti_windup else u_c, float(y[0])])

    def rates(self, y, c, u_c, u_a, act):
        return self.M @ c + self.G @ self.observer_input(y, u_c, u_a, act)

    def zoh(self, tc):
        """(Ad, Bd) with [[Ad, Bd], [0, I]] = expm([[M, G], [0, 0]] tc)."""
        if tc in self._zoh:
            return self._zoh[tc]
        n1 = self.n + 1
        big = np.zeros((n1 + 2, n1 + 2))
        big[:n1, :n1] = self.M
        big[:n1, n1:] = self.G
        E = expm(big * tc)
        self._zoh[tc] = E[:n1, :n1], E[:n1, n1:]
        return self._zoh[tc]

    def step(self, y, c, u_c, u_a, act, tc):
        Ad, Bd = self.zoh(tc)
        return Ad @ c + Bd @ self.observer_input(y, u_c, u_a, act)

    def signals(self, y, c):
        return {"zhat": np.array(c, float)}


class STA:
    """Super-twisting: s = y_n + sum c_i y_i, u_c = -k1 |s|^(1/2) sign(s) + v, v' = -k2 sign(s)
    (0 under anti-windup while saturated and v' u_c > 0), v(0) = 0."""

    name = "sta"
    euler = True

    def __init__(self, gains, n):
        self.c = np.array([float(gains[f"c{i}"]) for i in range(1, n)])
        self.k1, self.k2 = float(gains["k1"]), float(gains["k2"])
        self.n = n

    def surface(self, y):
        y = np.asarray(y, float)
        return float(y[-1] + self.c @ y[:-1])

    def initial(self, y0):
        return np.zeros(1)

    def command(self, y, c):
        s = self.surface(y)
        return -self.k1 * math.sqrt(abs(s)) * float(np.sign(s)) + float(c[0])

    def rates(self, y, c, u_c, u_a, act):
        dv = -self.k2 * float(np.sign(self.surface(y)))
        if act.with_anti_windup and act.saturated(u_c) and dv * u_c > 0:
            dv = 0.0
        return np.array([dv])

    def signals(self, y, c):
        return {"v": float(c[0]), "s": self.surface(y)}


CONTROLLERS = {"pid": PID, "adrc": ADRC, "sta": STA}


def controller_for(d):
    """The controller of parameter dict ``d`` (its JSON form: controller, gains, x0)."""
    return CONTROLLERS[d["controller"]](d["gains"], len(d["x0"]))


def advance(ctrl, y, c, u_c, u_a, act, tc):
    """One period of the controller's state (docs/baselines.md, "In the loop"): explicit
    Euler for pid and sta, the exact zero-order hold for adrc."""
    if ctrl.euler:
        return c + tc * ctrl.rates(y, c, u_c, u_a, act)
    return ctrl.step(y, c, u_c, u_a, act, tc)


# ------------------------------------------------------------------------- default gains


def default_gains(controller, n, g, w=5.0):
    """The documented defaults (docs/baselines.md, "Default gains") for order n, input gain g."""
    if controller == "pid":
        out = {"kp": math.comb(n + 1, 1) * w**n / g, "kd": math.comb(n + 1, 2) * w ** (n - 1) / g}
        for j in range(3, n + 1):
            out[f"kd{j - 1}"] = math.comb(n + 1, j) * w ** (n + 1 - j) / g
        return out | {"ki": w ** (n + 1) / g, "kb": 0.0}
    if controller == "adrc":
        return {"w_c": w, "w_o": 5 * w, "b0": g}
    if controller == "sta":
        L = 4 * w**2
        out = {f"c{i}": math.comb(n - 1, i - 1) * w ** (n - i) for i in range(1, n)}
        return out | {"k1": 1.5 * math.sqrt(L) / g, "k2": 1.1 * L / g}
    raise KeyError(controller)


# ------------------------------------------------------------------------- the loops


def _constants(d, constants, disturbance_scale=1.0):
    constants = d.get("plant_constants", {}) if constants is None else constants
    if d["plant"] == "one-link-arm":
        constants = {"N": 1.0, "M": 1.0, "m": 1.0, "g": 10.0, "L": 1.0} | dict(constants)
    return rs.scenario_constants(d["plant"], constants, disturbance_scale)


def _out_of_bounds(*arrays):
    return rs.out_of_bounds(*arrays, blowup=BLOWUP)


def _rk4(f, t, z, h):
    k1 = f(t, z)
    k2 = f(t + h / 2, z + h / 2 * k1)
    k3 = f(t + h / 2, z + h / 2 * k2)
    k4 = f(t + h, z + h * k3)
    return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate_continuous(d, constants, act, t1, dt, rk4_substeps=None):
    """The continuous loop: [x, c, effort] as one ODE, the controller seeing the true state,
    the plant getting u_a, effort' = u_a^2; output on t_k = k dt."""
    ctrl = controller_for(d)
    n = len(d["x0"])
    N = int(round(t1 / dt))
    t_grid = np.arange(N + 1) * dt
    x0 = np.array(d["x0"], float)

    def rhs(t, z):
        x, c = z[:n], z[n:-1]
        u_c = ctrl.command(x, c)
        if not np.isfinite(u_c):
            return np.full_like(z, np.nan)
        u_a = act.applied(u_c)
        dx = rs.plant_rhs(d["plant"], constants, t, x, u_a)
        return np.concatenate([dx, ctrl.rates(x, c, u_c, u_a, act), [u_a**2]])

    z0 = np.concatenate([x0, ctrl.initial(x0), [0.0]])
    if rk4_substeps is None and isinstance(ctrl, STA):
        rk4_substeps = STA_SUBSTEPS
    if rk4_substeps:
        z, h, zs = z0, dt / rk4_substeps, [z0]
        for k in range(N):
            for i in range(rk4_substeps):
                z = _rk4(rhs, k * dt + i * h, z, h)
            if _out_of_bounds(z[:-1]):
                break
            zs.append(z)
        z = np.array(zs)
    else:

        def escape(t, z):
            m = np.max(np.abs(z[:-1]))
            return BLOWUP - m if np.isfinite(m) else -1.0

        escape.terminal = True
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
        z = np.asarray(sol.y, float).reshape(len(z0), -1).T
    rows = []
    for zk in z:
        x, c = zk[:n], zk[n:-1]
        u_c = ctrl.command(x, c)
        if _out_of_bounds(x, c) or not np.isfinite(u_c):
            break
        rows.append((x, c, u_c, act.applied(u_c), zk[-1], ctrl.signals(x, c)))
    return _package(ctrl, t_grid, rows, act, t1, diverged=len(rows) < N + 1)


def simulate_sampled(d, constants, act, t1, dt, control_period, noise=None):
    """The sampled-data loop (docs/scenarios.md steps 1-3, docs/baselines.md "In the loop")."""
    ctrl = controller_for(d)
    n = len(d["x0"])
    N = int(round(t1 / dt))
    m = int(round(control_period / dt))
    if m < 1 or N % m:
        raise ValueError("t1 must be a whole number of control periods, each a multiple of dt")
    J = N // m
    noise = np.zeros((J + 1, n)) if noise is None else np.asarray(noise, float)
    tc = m * dt
    t_grid = np.arange(N + 1) * dt
    x = np.array(d["x0"], float)
    c = ctrl.initial(x)  # the controller's state from the initial state x(0), noise-free
    rows, samples = [], []
    for j in range(J + 1):
        y = x + (noise[j] if j < len(noise) else 0.0)
        u_c = ctrl.command(y, c)
        if _out_of_bounds(x, c) or not np.isfinite(u_c):
            break
        u_a = act.applied(u_c)
        signals = ctrl.signals(y, c)
        samples.append((y, u_c, u_a))
        if j == J:
            rows.append((x, c, u_c, u_a, _effort(rows, dt), signals))
            break
        k0 = j * m
        sol = solve_ivp(
            lambda t, xx, u=u_a: rs.plant_rhs(d["plant"], constants, t, xx, u),
            (t_grid[k0], t_grid[k0 + m]),
            x,
            method="DOP853",
            t_eval=t_grid[k0 : k0 + m + 1],
            rtol=RTOL,
            atol=ATOL,
        )
        xs = sol.y.T
        for i in range(m):
            rows.append((xs[i], c, u_c, u_a, _effort(rows, dt), signals))
        x = xs[m]
        if len(xs) < m + 1 or _out_of_bounds(x):
            break
        c = advance(ctrl, y, c, u_c, u_a, act, tc)
    out = _package(ctrl, t_grid, rows, act, t1, diverged=len(rows) < N + 1)
    out["samples"] = samples
    return out


def _effort(rows, dt):
    """The effort integral at the next grid time (u_a held over each dt interval)."""
    if not rows:
        return 0.0
    return rows[-1][4] + rows[-1][3] ** 2 * dt


def _package(ctrl, t_grid, rows, act, t1, diverged):
    K = len(rows)
    out = {
        "t": t_grid[:K],
        "x": np.array([r[0] for r in rows]).reshape(K, -1),
        "c": np.array([r[1] for r in rows]).reshape(K, -1),
        "u_c": np.array([r[2] for r in rows], float),
        "u": np.array([r[3] for r in rows], float),
        "effort": np.array([r[4] for r in rows], float),
        "diverged_at": float(t_grid[K]) if diverged else None,
    }
    for key in rows[0][5] if rows else ():
        out[key] = np.array([r[5][key] for r in rows], float)
    u_c = out["u_c"]
    out["saturation_fraction"] = (
        float(np.mean(np.abs(u_c) > act.u_max)) if act.u_max is not None and K else 0.0
    )
    return out


def simulate(
    d,
    t1,
    dt,
    u_max=None,
    anti_windup=True,
    control_period=None,
    noise=None,
    constants=None,
    disturbance_scale=1.0,
    rk4_substeps=None,
):
    """The closed loop of baseline parameter dict ``d`` (JSON form).

    Continuous without a control period and without noise; otherwise sampled-data with
    period ``control_period`` (dt when only noise is given). ``noise``: None or an array
    (periods + 1, n), row j added to sample j. Returns a dict with t, x, u (applied), u_c,
    c (the controller's state), effort, the controller's signals (z; zhat; v and s),
    diverged_at, saturation_fraction, and for the sampled loop the samples (y_j, u_c,j, u_a,j).
    ``rk4_substeps``: integrate the continuous loop by classical RK4 with this many steps per
    dt instead of DOP853 (default: DOP853, super-twisting ``STA_SUBSTEPS``); 1 is the
    library's own integration, for a check of the equations alone.
    """
    act = Actuator(u_max, anti_windup)
    constants = _constants(d, constants, disturbance_scale)
    if control_period is None and noise is None:
        return simulate_continuous(d, constants, act, t1, dt, rk4_substeps)
    tc = dt if control_period is None else control_period
    return simulate_sampled(d, constants, act, t1, dt, tc, noise)


def settling(ref, t1, eps=0.02):
    """(status, settling time): reference.settling's definitions (last exit from the band)."""
    return reference.settling(ref, t1, eps)
