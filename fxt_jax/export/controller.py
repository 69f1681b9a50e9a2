"""The sampled-data controller as a plain numpy object: ``reset(y0)``, then ``step(y) -> u``
once per control period, with no JAX tracing (a ROS node, a lab rig's real-time loop).

It is the law ``fxt simulate --control-period`` simulates (docs/scenarios.md, "Sampled-data
control"), written line by line after the JAX functions so that the two agree to rounding:

* the fuzzy basis (12) as a log-space softmax (:func:`fxt_jax.model.fuzzy.basis`);
* sig^a(x) = sign(x) exp(a log|x|) with sig(0) = 0 (:func:`fxt_jax.model.numerics.sig`);
* vartheta_1 = x_1, vartheta_i = sig^(1/tau_i)(x_i) - sig^(1/tau_i)(sigma_i) (15);
* sigma_(i+1) and u of (20)/(30)/(44)/(52) with the step gains kappa_i and the single power
  sig^(eta + tau - 2); the finite-time law drops the Psi_hat and 2^(3 beta - 2) terms
  (:func:`fxt_jax.model.backstepping.stabilising_law`);
* u_a = clip(u, -U, U) and the anti-windup weight w = min(1, U / |u|)
  (:func:`fxt_jax.sim.loop.saturate`);
* theta_hat, Psi_hat, phi, chi_hat advance by one explicit Euler step of Tc from the sample
  and the applied control (:func:`fxt_jax.sim.loop.controller_rates`,
  :func:`fxt_jax.sim.sampled_data.advance`);
* with a delay of d periods (docs/rig.md, :func:`fxt_jax.sim.rig.delayed`) the control
  applied in a period is the one sent d periods earlier (0 before any has arrived): the
  controller keeps its last d commands, and its laws are fed the one acting, limited and
  weighted as above, while ``step`` returns the command to send now.

The constants every step needs (tau_i, 1/tau_i, the powers, 2^(3 beta - 2)) are computed once
here, by the same float64 arithmetic as the JAX code, and are the numbers the C export bakes
in (:mod:`fxt_jax.export.c_code`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fxt_jax.errors import InputError
from fxt_jax.sim.rig import MAX_DELAY

#: the baseline controllers, whose sets :class:`Controller` hands to fxt_jax.export.baselines
BASELINE_KINDS = ("pid", "adrc", "sta")


class Gains(NamedTuple):
    """Every number the controller uses, derived once from a parameter set (float64).

    Per state i = 0..n-1 (the paper's i + 1): ``tau[i]`` is tau_(i+1) of (15) (tau has n + 1
    entries), ``inv_tau[i] = 1 / tau[i]``, ``drive_power[i] = 2 - tau[i + 1]`` (the adaptive
    laws' sig power and the 1/4 term's), ``fxt_power[i] = eta + tau[i + 1] - 2``; ``exp2`` is
    2^(3 beta - 2); ``rules[i]`` the number of rules l_i of the i-th fuzzy system.
    """

    n: int
    fixed_time: bool
    grid: bool
    psi: float
    ell: float
    mu: float
    exp2: float
    tau: np.ndarray
    inv_tau: np.ndarray
    drive_power: np.ndarray
    fxt_power: np.ndarray
    gamma: np.ndarray
    delta: np.ndarray
    damping: np.ndarray
    kappa: np.ndarray
    chi_hat0: float
    psi_hat0: np.ndarray
    centers: np.ndarray
    two_width_sq: float
    rules: tuple


def gains(params) -> Gains:
    """The :class:`Gains` of a :class:`~fxt_jax.params.ParamSet` (its plant and x0 unused)."""
    f64 = lambda v: np.asarray(v, np.float64)  # noqa: E731
    n = params.n
    b, beta = f64(params.b), f64(params.beta)
    tau = 1.0 + b * np.arange(n + 1, dtype=np.float64)  # fxt_jax.model.backstepping.taus
    eta = beta * (2.0 - b)
    m = int(np.shape(params.centers)[0])
    grid = params.rules == "grid"
    return Gains(
        n=n,
        fixed_time=params.controller == "fixed-time",
        grid=grid,
        psi=float(params.psi),
        ell=float(params.ell),
        mu=float(params.mu),
        exp2=float(np.exp2(3.0 * beta - 2.0)),
        tau=tau,
        inv_tau=1.0 / tau[:n],
        drive_power=2.0 - tau[1:],
        fxt_power=eta + tau[1:] - 2.0,
        gamma=f64(params.gamma).copy(),
        delta=f64(params.delta).copy(),
        damping=f64(params.observer_damping).copy(),
        kappa=f64(params.kappa).copy(),
        chi_hat0=float(params.chi_hat0),
        psi_hat0=f64(params.psi_hat0).copy(),
        centers=f64(params.centers).copy(),
        two_width_sq=float(2.0 * np.square(f64(params.width))),
        rules=tuple(m ** (i + 1) if grid else m for i in range(n)),
    )


def sig(x, a, real=np.float64):
    """sig^a(x) = sign(x) exp(a log|x|), and exactly 0 at x = 0 (as the JAX ``sig``)."""
    x = real(x)
    if x == 0:
        return real(0.0)
    magnitude = np.exp(real(a) * np.log(np.abs(x)))
    return magnitude if x > 0 else -magnitude


def basis(xs, g: Gains, real=np.float64) -> np.ndarray:
    """The normalised fuzzy basis varphi_i of (12) for inputs ``xs`` = (x_1..x_i): a softmax
    of the summed log-memberships (rule layout ``shared`` or ``grid``, first input slowest)."""
    xs = np.asarray(xs, real)
    log_mu = -np.square(xs[:, None] - g.centers.astype(real)[None, :]) / real(g.two_width_sq)
    if g.grid:
        logits = log_mu[0]
        for row in log_mu[1:]:
            logits = (logits[:, None] + row[None, :]).reshape(-1)
    else:
        logits = log_mu[0]
        for row in log_mu[1:]:
            logits = logits + row
    unnormalised = np.exp(logits - np.max(logits))
    return unnormalised / np.sum(unnormalised)


class ControllerState(NamedTuple):
    """The controller's state c = (theta_hat_1..n, Psi_hat, phi, chi_hat) (docs/scenarios.md).

    theta_hat: tuple of n arrays of shapes (l_i,); psi_hat, phi: (n,); chi_hat: scalar.
    """

    theta_hat: tuple
    psi_hat: np.ndarray
    phi: np.ndarray
    chi_hat: float


#: {controller: its Controller subclass}, filled by fxt_jax.export.baselines (which the package
#: imports) so that this module does not import it back
BASELINE_LAWS: dict = {}


class Controller:
    """The sampled-data controller of a parameter set, for a real-time loop (numpy only).

    For a baseline set (``controller`` ``pid``, ``adrc`` or ``sta``) it is that baseline's law
    (:mod:`fxt_jax.export.baselines`, a subclass with the same arguments and interface; its
    ``state`` is ``PIDState(z)``, ``ADRCState(zhat)`` or ``STAState(v)``).

    Every control period Tc: ``u = controller.step(y)`` with ``y`` the measured state (n,);
    send ``u`` (already clipped at ``u_max`` when a limit is set) to the actuator now. Without a
    delay it is the control for the period starting now, held until the next call. With
    ``delay`` d the rig takes d periods to apply it (the period starting d calls later):
    ``u_acting`` is the control the controller counts on for the period starting now, the u
    it returned d calls earlier (0 for the first d calls). ``reset(y0)`` starts it from the
    first measurement, as the simulation starts phi(0) = x(0); the first ``step`` takes that
    same measurement.

    Args:
      params: a :class:`~fxt_jax.params.ParamSet` (gains, fuzzy layout, controller kind; its
        plant and x0 are not used).
      control_period: Tc in seconds (> 0), the period ``step`` is called at.
      u_max: actuator limit U (> 0), or None for none.
      anti_windup: with a limit, scale the adaptive laws' driving terms by w = min(1, U/|u|)
        (of the control acting).
      dtype: ``numpy.float64`` (the simulation's arithmetic) or ``numpy.float32``.
      delay: d, the whole control periods from ``step``'s return to the actuator applying it
        (docs/rig.md); 0 (none) by default.

    Attributes:
      state: the :class:`ControllerState` (before the next step).
      u_command: the last commanded control (before the limit); ``saturated``: whether it
        exceeded the limit. A non-finite ``u`` means the controller itself diverged.
      u_acting: the control acting in the period of the last ``step`` (equal to its return
        value without a delay); ``in_flight``: the commands sent and not yet acting, oldest
        first (d of them).
    """

    def __new__(cls, params=None, *args, **kwargs):
        # a baseline's set (pid, adrc, sta) gets its own law (fxt_jax.export.baselines)
        if cls is Controller and getattr(params, "controller", None) in BASELINE_KINDS:
            cls = BASELINE_LAWS[params.controller]
        return super().__new__(cls)

    def __init__(
        self, params, control_period, u_max=None, anti_windup=True, dtype=np.float64, delay=0
    ):
        self._setup(control_period, u_max, anti_windup, dtype, delay)
        self.gains = gains(params)

    def _setup(self, control_period, u_max, anti_windup, dtype, delay) -> None:
        """Check and keep the arguments every controller shares."""
        if not (
            isinstance(delay, (int, np.integer))
            and not isinstance(delay, bool)
            and 0 <= delay <= MAX_DELAY
        ):
            why = f"must be a whole number of control periods in [0, {MAX_DELAY}]"
            raise InputError("delay", delay, why)
        tc = float(control_period)
        if not (math.isfinite(tc) and tc > 0):
            raise InputError("control_period", control_period, "must be a number > 0")
        if u_max is not None and not (math.isfinite(float(u_max)) and float(u_max) > 0):
            raise InputError("u_max", u_max, "must be a number > 0 (or None: no limit)")
        if np.dtype(dtype) not in (np.dtype(np.float64), np.dtype(np.float32)):
            raise InputError("dtype", dtype, "must be float64 or float32")
        self.control_period = tc
        self.u_max = None if u_max is None else float(u_max)
        self.anti_windup = bool(anti_windup)
        self.real = np.dtype(dtype).type
        self.delay = int(delay)
        self.state: ControllerState | None = None
        self._forget()

    def _forget(self) -> None:
        """Nothing commanded, nothing sent yet."""
        self.u_command, self.saturated, self.u_acting = None, False, None
        self._queue = [self.real(0.0)] * self.delay

    @property
    def in_flight(self) -> tuple:
        """The commands sent and not yet acting, oldest first (before the limit)."""
        return tuple(float(v) for v in self._queue)

    def _actuate(self, u_command):
        """(the commanded control acting in this period, it limited, its anti-windup weight
        w = min(1, U / |u|), None where anti-windup does not act) for the command
        ``u_command`` computed now, which is queued: the one acting is the command of d calls
        ago (0 for the first d; ``u_command`` itself without a delay). Records ``u_command``,
        ``saturated`` and ``u_acting``."""
        r = self.real
        self._queue.append(u_command)
        acting = self._queue.pop(0)
        u, weight = acting, None
        if self.u_max is not None:
            limit = r(self.u_max)
            u = np.clip(acting, -limit, limit)
            if self.anti_windup:
                weight = limit / np.abs(acting) if np.abs(acting) > limit else r(1.0)
        self.u_command = float(u_command)
        self.saturated = self.u_max is not None and bool(np.abs(u_command) > self.u_max)
        self.u_acting = float(u)
        return acting, u, weight

    def _sent(self) -> float:
        """The command to send: the last ``u_command``, limited."""
        if self.u_max is None:
            return self.u_command
        limit = self.real(self.u_max)
        return float(np.clip(self.real(self.u_command), -limit, limit))

    @property
    def n(self) -> int:
        return self.gains.n

    def _vector(self, y, name):
        y = np.asarray(y, self.real).reshape(-1)
        if y.shape != (self.n,):
            raise InputError(name, list(y.shape), f"expected {self.n} values, one per state")
        return y

    def reset(self, y0) -> None:
        """theta_hat = 0, Psi_hat = psi_hat0, phi = y0 (the first measurement), chi_hat =
        chi_hat0 (``fxt_jax.sim.loop.initial_state``)."""
        g, r = self.gains, self.real
        self.state = ControllerState(
            theta_hat=tuple(np.zeros(count, r) for count in g.rules),
            psi_hat=g.psi_hat0.astype(r),
            phi=self._vector(y0, "y0").copy(),
            chi_hat=r(g.chi_hat0),
        )
        self._forget()

    def _law(self, i, vartheta, chi_hat, theta_phi, psi_hat_i, last):
        """sigma_(i+1) of (20)/(30)/(44), or u of (52) when ``last``."""
        g, r = self.gains, self.real
        gain = r(g.ell) * chi_hat + r(g.psi) + r(0.0 if last else 1.0)
        feedback = sig(vartheta, g.tau[i + 1], r) * gain + r(0.25) * sig(
            vartheta, g.drive_power[i], r
        )
        compensation = theta_phi
        if g.fixed_time:
            feedback = feedback + r(g.exp2) * sig(vartheta, g.fxt_power[i], r)
            compensation = compensation + psi_hat_i
        return -r(g.kappa[i]) * feedback - compensation

    def step(self, y) -> float:
        """The command to send now, from measurement ``y`` (n,) (class docstring); the state
        then advances by one Euler step of Tc fed the control acting in this period (the
        sampled-data law)."""
        if self.state is None:
            raise RuntimeError("Controller.step before reset(y0)")
        g, r, s = self.gains, self.real, self.state
        y = self._vector(y, "y")
        sigma = r(0.0)
        varthetas, bases, theta_phis = [], [], []
        for i in range(g.n):
            if i == 0:
                vartheta = y[0]  # tau_1 = 1 and sigma_1 = 0: vartheta_1 = x_1 exactly
            else:
                vartheta = sig(y[i], g.inv_tau[i], r) - sig(sigma, g.inv_tau[i], r)
            basis_i = basis(y[: i + 1], g, r)
            theta_phi = r(np.dot(s.theta_hat[i], basis_i))
            varthetas.append(vartheta)
            bases.append(basis_i)
            theta_phis.append(theta_phi)
            sigma = self._law(i, vartheta, s.chi_hat, theta_phi, s.psi_hat[i], i == g.n - 1)
        _, u, weight = self._actuate(sigma)
        weight = r(1.0) if weight is None else weight
        tc = r(self.control_period)
        theta_hat = tuple(
            th + tc * (weight * (sig(v, g.drive_power[i], r) * b) - r(g.gamma[i]) * th)
            for i, (th, v, b) in enumerate(zip(s.theta_hat, varthetas, bases))
        )
        x_next = np.concatenate([y[1:], np.asarray([u], r)])
        innovation = y - s.phi
        dpsi = g.delta.astype(r) * innovation
        dphi = x_next + np.asarray(theta_phis, r) + s.psi_hat + g.damping.astype(r) * innovation
        drive = r(g.ell) * np.sum(np.square(np.asarray(varthetas, r)))
        dchi = weight * drive - r(g.mu) * r(g.psi) * s.chi_hat
        self.state = ControllerState(
            theta_hat=theta_hat,
            psi_hat=s.psi_hat + tc * dpsi,
            phi=s.phi + tc * dphi,
            chi_hat=s.chi_hat + tc * dchi,
        )
        return self._sent()
