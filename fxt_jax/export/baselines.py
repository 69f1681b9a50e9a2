"""The baseline controllers' sampled-data laws (PID, ADRC, super-twisting) as numpy objects,
with the paper's law's interface (:class:`fxt_jax.export.controller.Controller`, which builds
one of these for a set whose ``controller`` is ``pid``, ``adrc`` or ``sta``).

Written line by line after :mod:`fxt_jax.model.baselines` and the sampled-data loop
(:func:`fxt_jax.sim.sampled_data.advance`, docs/baselines.md): per period the controller
measures y, commands u_c, applies u_a = clip(u_c, -U, U), then its state advances by one
period. "Saturated" for anti-windup is the loop's ``Actuation.saturated`` (w = U / |u_c| < 1),
and anti-windup acts only with a limit that is not switched off (``Actuation.weight`` None
otherwise). With a delay of d periods, u_c and u_a in the laws below are the command acting
in the period (sent d periods earlier, 0 before) and it limited (docs/rig.md):

* ``pid``: u_c = -(k_i z + sum_j k_j y_j); z += Tc z' with z' = y_1, or 0 while saturated and
  -y_1 u_c > 0 (kb = 0), or y_1 - (kb / k_i)(u_a - u_c) (kb > 0);
* ``adrc``: u_c = (-sum_i k_i zhat_i - zhat_(n+1)) / b0; zhat = Ad zhat + Bd (u_o, y_1) with
  u_o = u_a under anti-windup, u_c otherwise; Ad, Bd are computed once, in float64, by the
  library's own :func:`fxt_jax.model.baselines.eso_zoh` (JAX's matrix exponential), the
  numbers the simulation uses;
* ``sta``: s = y_n + sum_i c_i y_i, u_c = -k_1 sig^(1/2)(s) + v (sig(0) = 0); v += Tc v' with
  v' = -k_2 sign(s) (sign(0) = 0), or 0 while saturated and v' u_c > 0.

The constants (:func:`baseline_gains`) are those the C export bakes in
(:mod:`fxt_jax.export.c_baselines`).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from fxt_jax.export.controller import BASELINE_KINDS, BASELINE_LAWS, Controller, sig

KINDS = BASELINE_KINDS


class BaselineGains(NamedTuple):
    """Every number a baseline uses, derived once from a parameter set (float64).

    ``gains``: the set's gains by key (floats); ``k``: for ``pid`` k_1..k_n on y, for
    ``adrc`` k_1..k_n on zhat_1..zhat_n (k_i = C(n, i-1) w_c^(n-i+1)), for ``sta`` the surface
    coefficients c_1..c_(n-1); ``kb_over_ki``: kb / k_i (``pid``); ``ad``, ``bd``: the observer's
    zero-order-hold matrices (n+1, n+1) and (n+1, 2) at the control period (``adrc``).
    """

    controller: str
    n: int
    gains: dict
    k: np.ndarray
    kb_over_ki: float
    ad: np.ndarray | None
    bd: np.ndarray | None


@functools.cache
def _adrc_jit():
    import jax
    import jax.numpy as jnp

    from fxt_jax.model.baselines import eso_zoh

    def constants(n, w_c, w_o, b0, tc):
        # k as fxt_jax.model.baselines.ADRC.command computes it; Ad, Bd as ADRC.update does
        k = jnp.stack([math.comb(n, i) * w_c ** (n - i) for i in range(n)])
        return (k, *eso_zoh(n, w_o, b0, tc))

    return jax.jit(constants, static_argnums=0)


def _adrc_constants(n, w_c, w_o, b0, tc):
    """(k, Ad, Bd) of ADRC, one compiled function per order n."""
    return _adrc_jit()(n, w_c, w_o, b0, tc)


def baseline_gains(params, control_period) -> BaselineGains:
    """The :class:`BaselineGains` of a baseline :class:`~fxt_jax.params.ParamSet` at Tc."""
    import jax
    import jax.numpy as jnp

    from fxt_jax.model.baselines import pid_keys, sta_keys

    name, n = params.controller, params.n
    if name not in KINDS:
        raise ValueError(f"controller {name!r} is not a baseline ({', '.join(KINDS)})")
    values = {key: float(v) for key, v in params.gains.items()}
    ad = bd = None
    kb_over_ki = 0.0
    if name == "pid":
        k = np.asarray([values[key] for key in pid_keys(n)], np.float64)
        kb_over_ki = float(np.float64(values["kb"]) / np.float64(values["ki"]))
    elif name == "sta":
        k = np.asarray([values[key] for key in sta_keys(n)], np.float64).reshape(-1)
    else:
        with jax.enable_x64(True):  # the simulation's float64 arithmetic, whatever the caller's
            args = [jnp.asarray(values[key], jnp.float64) for key in ("w_c", "w_o", "b0")]
            tc = jnp.asarray(float(control_period), jnp.float64)
            k, ad, bd = (np.asarray(a, np.float64) for a in _adrc_constants(n, *args, tc))
    return BaselineGains(name, n, values, np.asarray(k, np.float64), kb_over_ki, ad, bd)


class PIDState(NamedTuple):
    """z: the integral of y_1 (scalar)."""

    z: float


class ADRCState(NamedTuple):
    """zhat: the extended state observer, (n + 1,)."""

    zhat: np.ndarray


class STAState(NamedTuple):
    """v: the super-twisting integral term (scalar)."""

    v: float


class BaselineController(Controller):
    """A baseline's sampled-data controller (module docstring); built by
    :class:`~fxt_jax.export.controller.Controller` from a baseline parameter set, with its
    arguments, ``reset(y0)``, ``step(y) -> u``, ``state``, ``u_command`` and ``saturated``."""

    def __init__(
        self, params, control_period, u_max=None, anti_windup=True, dtype=np.float64, delay=0
    ):
        self._setup(control_period, u_max, anti_windup, dtype, delay)
        self.gains = baseline_gains(params, self.control_period)

    def reset(self, y0) -> None:
        """The state from the first measurement y0 (``initial_state`` of the controller)."""
        self.state = self._initial(self._vector(y0, "y0"))
        self._forget()

    def step(self, y) -> float:
        """The command to send now, from measurement ``y`` (n,); the state then advances by
        one period fed the control acting in it (module docstring)."""
        if self.state is None:
            raise RuntimeError("Controller.step before reset(y0)")
        y = self._vector(y, "y")
        acting, u, weight = self._actuate(self._command(y))
        # windup: None where no anti-windup acts, else whether the acting command saturates
        windup = None if weight is None else bool(weight < self.real(1.0))
        self.state = self._advance(y, acting, u, windup)
        return self._sent()

    def _initial(self, y0):
        raise NotImplementedError

    def _command(self, y):
        raise NotImplementedError

    def _advance(self, y, commanded, u, windup):
        """The next state from the sample ``y`` and the control acting in the period: as
        commanded (``commanded``), limited (``u``), saturated for anti-windup (``windup``)."""
        raise NotImplementedError


class PIDController(BaselineController):
    def _initial(self, y0):
        return PIDState(self.real(0.0))

    def _command(self, y):
        r, g = self.real, self.gains
        return -(r(g.gains["ki"]) * self.state.z + r(np.dot(g.k.astype(r), y)))

    def _advance(self, y, commanded, u, windup):
        r, g = self.real, self.gains
        rate = y[0]
        if windup is not None:
            if g.gains["kb"] > 0:
                rate = y[0] - r(g.kb_over_ki) * (u - commanded)
            elif windup and -y[0] * commanded > 0:
                rate = r(0.0)
        return PIDState(self.state.z + r(self.control_period) * rate)


class ADRCController(BaselineController):
    def _initial(self, y0):
        return ADRCState(np.concatenate([y0, np.zeros(1, self.real)]))

    def _command(self, y):
        r, g, zhat = self.real, self.gains, self.state.zhat
        n = g.n
        return (-r(np.dot(g.k.astype(r), zhat[:n])) - zhat[n]) / r(g.gains["b0"])

    def _advance(self, y, commanded, u, windup):
        r, g = self.real, self.gains
        fed = commanded if windup is None else u
        inputs = np.asarray([fed, y[0]], r)
        return ADRCState(g.ad.astype(r) @ self.state.zhat + g.bd.astype(r) @ inputs)


class STAController(BaselineController):
    def _initial(self, y0):
        return STAState(self.real(0.0))

    def surface(self, y):
        """s = y_n + sum_(i<n) c_i y_i (summed in the model's order)."""
        r = self.real
        total = r(0.0)
        for i, c in enumerate(self.gains.k):
            total = total + r(c) * y[i]
        return y[self.n - 1] + total

    def _command(self, y):
        r = self.real
        self._s = self.surface(y)
        return -r(self.gains.gains["k1"]) * sig(self._s, 0.5, r) + self.state.v

    def _advance(self, y, commanded, u, windup):
        r = self.real
        rate = -r(self.gains.gains["k2"]) * r(np.sign(self._s))
        if windup and rate * commanded > 0:
            rate = r(0.0)
        return STAState(self.state.v + r(self.control_period) * rate)


CLASSES = {"pid": PIDController, "adrc": ADRCController, "sta": STAController}
BASELINE_LAWS.update(CLASSES)
