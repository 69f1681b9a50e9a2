"""The controllers an engineer would use instead of the paper's: PID, linear ADRC and the
super-twisting algorithm, for any order n of the strict-feedback plants (1).

Like the paper's law they know the plant only through its input gain (the default gains of
``fxt_jax.params.baseline_sets`` divide by its nominal value); no model of f or d. Each
reads the measured state y (the sampled, noisy x in the sampled-data loop). Gains are the
parameter set's ``gains`` object (docs/baselines.md has the equations and the defaults).

* ``pid``: u = -(k_i z + sum_j k_j y_j) with z' = y_1. Anti-windup (with a limit, unless
  switched off): conditional integration (z stops while the actuator saturates and
  integrating would push u further into the limit) when ``kb`` = 0, back-calculation
  z' = y_1 - (kb / k_i)(u_applied - u_commanded) when ``kb`` > 0.
* ``adrc``: an extended state observer of order n + 1 on y_1 (bandwidth w_o, gains
  l_i = C(n+1, i) w_o^i) estimates y_1, ..., y_1^(n-1) and the total disturbance;
  u = (-sum_i k_i zhat_i - zhat_(n+1)) / b0 with k_i = C(n, i-1) w_c^(n-i+1). The observer is
  fed the applied control (its anti-windup; the commanded one with anti-windup off). In the
  sampled-data loop it advances by the exact zero-order-hold discretisation of its linear
  dynamics with y_1 and u held over the period (a matrix exponential), not by Euler.
* ``sta``: s = y_n + sum_(i<n) c_i y_i, u = -k_1 sig^(1/2)(s) + v, v' = -k_2 sign(s), without
  an equivalent control (the c_i y_(i+1) terms of s' are left to the algorithm as a
  perturbation). Anti-windup: v stops while saturated and v' pushes u further into the limit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import jax.scipy.linalg as jsl

from fxt_jax.model.controller import Actuation, Controller, Gain
from fxt_jax.model.numerics import sig


class Signals(NamedTuple):
    """A baseline's signals: ``u`` (applied when a limit is set), ``u_command`` (the
    commanded control when a limit applies, else None) and ``s`` (the sliding variable of
    ``sta``, the integrated error of ``pid``, the disturbance estimate of ``adrc``)."""

    u: jnp.ndarray
    s: jnp.ndarray
    u_command: jnp.ndarray | None = None


def _pushes_further(rate, act: Actuation):
    """True where a state with derivative ``rate`` whose growth raises u (sign +1) would
    drive a saturated actuator further into its limit."""
    return act.saturated & (rate * act.commanded > 0)


# --- PID --------------------------------------------------------------------------------------


def pid_keys(n: int) -> tuple:
    """Keys of k_1..k_n: ``kp``, ``kd``, then ``kd2``, ``kd3``, ... for higher derivatives."""
    return ("kp", "kd", *(f"kd{j}" for j in range(2, n)))[:n]


class PIDState(NamedTuple):
    """x: plant state (n,); z: the integral of y_1, shape ()."""

    x: jnp.ndarray
    z: jnp.ndarray


class PID(Controller):
    """PID on the measured state (module docstring)."""

    name = "pid"

    def initial_state(self, p, dtype) -> PIDState:
        return PIDState(jnp.asarray(p.x0, dtype), jnp.zeros((), dtype))

    def command(self, t, y: PIDState, p) -> Signals:
        k = jnp.stack([p.gains[key] for key in pid_keys(p.n)])
        return Signals(u=-(p.gains["ki"] * y.z + jnp.dot(k, y.x)), s=y.z)

    def rates(self, t, y: PIDState, signals, act: Actuation, p) -> PIDState:
        if act.weight is None:
            return PIDState(None, y.x[0])
        ki, kb = p.gains["ki"], p.gains["kb"]
        # z grows with y_1 and lowers u (du/dz = -k_i): it pushes further when -y_1 u > 0
        clamped = jnp.where(_pushes_further(-y.x[0], act), 0.0, y.x[0])
        tracking = y.x[0] - kb / ki * (act.applied - act.commanded)
        return PIDState(None, jnp.where(kb > 0, tracking, clamped))

    def component_names(self, n: int) -> tuple:
        return (*(f"x_{i + 1}" for i in range(n)), "z")

    def record(self, y: PIDState, signals) -> dict:
        return {"z": y.z}

    def gains(self, n: int) -> tuple:
        return (
            *(
                Gain(key, f"gain k_{j + 1} on y_{j + 1}", 1e-2, 1e4)
                for j, key in enumerate(pid_keys(n))
            ),
            Gain("ki", "integral gain k_i", 1e-2, 1e5),
            Gain("kb", "back-calculation gain (0: conditional integration)", 1e-2, 1e3, 0.0, True),
        )


# --- ADRC -------------------------------------------------------------------------------------


class ADRCState(NamedTuple):
    """x: plant state (n,); zhat: the extended state observer, shape (n + 1,)."""

    x: jnp.ndarray
    zhat: jnp.ndarray


def eso_matrices(n: int, w_o, b0):
    """(M, G) of the observer zhat' = M zhat + G (u, y_1): M = A - L C with A the chain of
    integrators of order n + 1, C = e_1^T, L_i = C(n+1, i) w_o^i; G = [b0 e_n, L]."""
    size = n + 1
    ell = jnp.stack([math.comb(size, i) * w_o**i for i in range(1, size + 1)])
    shift = jnp.eye(size, k=1, dtype=ell.dtype)
    m = shift - jnp.outer(ell, jnp.eye(size, dtype=ell.dtype)[0])
    g = jnp.stack([b0 * jnp.eye(size, dtype=ell.dtype)[n - 1], ell], axis=1)
    return m, g


def zoh_matrices(m, g, tc):
    """(Ad, Bd) with zhat(t + tc) = Ad zhat(t) + Bd (u, y_1) for u, y_1 held over the period:
    the exact zero-order-hold discretisation, from one exponential of [[M, G], [0, 0]] tc."""
    size, inputs = g.shape
    block = jnp.zeros((size + inputs, size + inputs), m.dtype)
    block = block.at[:size, :size].set(m).at[:size, size:].set(g)
    e = jsl.expm(block * tc)
    return e[:size, :size], e[:size, size:]


def eso_zoh(n: int, w_o, b0, tc):
    """(Ad, Bd) of the observer (:func:`eso_matrices`) over one period ``tc``, computed in the
    balanced coordinates zhat_i / w_o^(i-1), where every entry of M is O(w_o): in the raw
    coordinates L grows as w_o^(n+1) and the exponential of so non-normal a matrix loses every
    digit to scaling and squaring (w_o = 700, Tc = 10 ms: NaN, an observer that diverges in
    its first period); the similarity transform is exact, so the result is the same map."""
    m, g = eso_matrices(n, w_o, b0)
    d = w_o ** jnp.arange(n + 1, dtype=m.dtype)
    ad, bd = zoh_matrices(m * d[None, :] / d[:, None], g / d[:, None], tc)
    return ad * d[:, None] / d[None, :], bd * d[:, None]


class ADRC(Controller):
    """Linear ADRC (module docstring)."""

    name = "adrc"

    def initial_state(self, p, dtype) -> ADRCState:
        """zhat(0) = (x_1(0), ..., x_n(0), 0): the initial state as the paper's observers take
        it (phi(0) = x(0)); the derivatives of y_1 are the chain's states where f, d vanish."""
        x0 = jnp.asarray(p.x0, dtype)
        return ADRCState(x0, jnp.concatenate([x0, jnp.zeros((1,), dtype)]))

    def command(self, t, y: ADRCState, p) -> Signals:
        n, w_c = p.n, p.gains["w_c"]
        k = jnp.stack([math.comb(n, i) * w_c ** (n - i) for i in range(n)])
        u = (-jnp.dot(k, y.zhat[:n]) - y.zhat[n]) / p.gains["b0"]
        return Signals(u=u, s=y.zhat[n])

    def _fed(self, act: Actuation):
        return act.commanded if act.weight is None else act.applied

    def rates(self, t, y: ADRCState, signals, act: Actuation, p) -> ADRCState:
        m, g = eso_matrices(p.n, p.gains["w_o"], p.gains["b0"])
        return ADRCState(None, m @ y.zhat + g @ jnp.stack([self._fed(act), y.x[0]]))

    def update(self, t, y: ADRCState, signals, act: Actuation, p, tc) -> ADRCState:
        ad, bd = eso_zoh(p.n, p.gains["w_o"], p.gains["b0"], tc)
        return ADRCState(y.x, ad @ y.zhat + bd @ jnp.stack([self._fed(act), y.x[0]]))

    def component_names(self, n: int) -> tuple:
        return (*(f"x_{i + 1}" for i in range(n)), *(f"zhat_{i + 1}" for i in range(n + 1)))

    def record(self, y: ADRCState, signals) -> dict:
        return {"zhat": y.zhat}

    def gains(self, n: int) -> tuple:
        return (
            Gain("w_c", "controller bandwidth w_c [rad/s]", 0.3, 100.0),
            Gain("w_o", "observer bandwidth w_o [rad/s]", 1.0, 1000.0),
            Gain("b0", "input gain estimate b0", 0.1, 10.0),
        )


# --- super-twisting ---------------------------------------------------------------------------


def sta_keys(n: int) -> tuple:
    """Keys of the surface coefficients c_1..c_(n-1)."""
    return tuple(f"c{i}" for i in range(1, n))


class STAState(NamedTuple):
    """x: plant state (n,); v: the algorithm's integral term, shape ()."""

    x: jnp.ndarray
    v: jnp.ndarray


class STA(Controller):
    """Super-twisting sliding mode (module docstring)."""

    name = "sta"

    def initial_state(self, p, dtype) -> STAState:
        return STAState(jnp.asarray(p.x0, dtype), jnp.zeros((), dtype))

    def surface(self, y, p):
        """s = y_n + sum_(i<n) c_i y_i."""
        c = [p.gains[key] for key in sta_keys(p.n)]
        return y.x[p.n - 1] + sum(ci * y.x[i] for i, ci in enumerate(c))

    def command(self, t, y: STAState, p) -> Signals:
        s = self.surface(y, p)
        return Signals(u=-p.gains["k1"] * sig(s, 0.5) + y.v, s=s)

    def rates(self, t, y: STAState, signals, act: Actuation, p) -> STAState:
        rate = -p.gains["k2"] * jnp.sign(signals.s)
        if act.weight is None:
            return STAState(None, rate)
        return STAState(None, jnp.where(_pushes_further(rate, act), 0.0, rate))

    def component_names(self, n: int) -> tuple:
        return (*(f"x_{i + 1}" for i in range(n)), "v")

    def record(self, y: STAState, signals) -> dict:
        return {"v": y.v, "s": signals.s}

    def switching(self, y: STAState, signals):
        """s: the argument of sig^(1/2) and of sign."""
        return signals.s[None]

    def gains(self, n: int) -> tuple:
        return (
            *(Gain(key, f"surface coefficient c_{key[1:]}", 0.1, 100.0) for key in sta_keys(n)),
            Gain("k1", "proportional gain k_1 on sig^(1/2)(s)", 0.1, 1e3),
            Gain("k2", "integral gain k_2 on sign(s)", 0.1, 1e4),
        )
