"""The controller interface: what the closed loop needs from a control law.

A controller is a static, hashable object chosen by a parameter set's ``controller`` key
(``fxt_jax.model.registry``); its numbers live in the parameter set, so they are traced,
differentiable and vmappable. The closed-loop state is the controller's own NamedTuple whose
first field is the plant state ``x``; the loop (``fxt_jax.sim.loop``, the sampled-data loop
``fxt_jax.sim.sampled_data``) integrates ``x`` and asks the controller for the rest:

* ``initial_state(p, dtype)``: the loop state at t0, the controller's part from the first
  measurement x(0) = ``p.x0``;
* ``command(t, y, p)``: its signals at the measurement ``y`` (a NamedTuple with fields ``u``,
  the commanded control, and ``u_command``, set by the loop when the actuator saturates);
* ``rates(t, y, signals, act, p)``: its state's time derivative (the ``x`` field None) in the
  continuous loop, fed the :class:`Actuation`;
* ``update(t, y, signals, act, p, tc)``: its state one control period ``tc`` later in the
  sampled-data loop (default: one explicit Euler step of ``rates``);
* what anti-windup acts on: ``rates``/``update`` get ``act.weight``, None where no anti-windup
  acts (no limit, or switched off);
* diagnosis of a diverged run (``component_magnitudes``, ``component_names``,
  ``runaway_magnitude``) and what a stored trajectory keeps (``record``);
* its tunable gains (:class:`Gain`: reparameterisation and the global phase's range).

The paper's two laws are :class:`fxt_jax.model.paper_law.PaperLaw`; PID, ADRC and
super-twisting are in :mod:`fxt_jax.model.baselines`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Actuation(NamedTuple):
    """The control as the actuator applied it.

    Attributes:
      applied: u after the limit, clip(u, -U, U) (the commanded u without a limit).
      commanded: u as the controller commanded it.
      weight: the anti-windup weight w = min(1, U / |u|) where anti-windup acts, None where
        it does not (no limit, or ``--no-anti-windup``).
    """

    applied: jnp.ndarray
    commanded: jnp.ndarray
    weight: jnp.ndarray | None = None

    @property
    def saturated(self):
        """True while the commanded control exceeds the limit (False without anti-windup)."""
        return False if self.weight is None else self.weight < 1.0


class Gain(NamedTuple):
    """A tunable scalar gain of a baseline controller.

    Attributes:
      key: its name in the parameter set's ``gains`` object.
      meaning: one line for the schema table and ``--help``.
      lo, hi: the global phase's log-uniform range (``tuning.global_phase``).
      minimum: the smallest allowed value (gains are > 0 unless ``minimum`` is 0 and
        ``inclusive``).
      inclusive: whether ``minimum`` itself is allowed.
    """

    key: str
    meaning: str
    lo: float
    hi: float
    minimum: float = 0.0
    inclusive: bool = False


class Controller:
    """Base of every control law (module docstring); subclasses set ``name`` and override."""

    name: str = ""
    paper: bool = False  # the paper's laws keep their own parameter keys (psi, ell, ...)

    def __hash__(self):
        return hash((type(self), self.name))

    def __eq__(self, other):
        return type(self) is type(other) and self.name == other.name

    def initial_state(self, p, dtype):
        raise NotImplementedError

    def command(self, t, y, p):
        raise NotImplementedError

    def rates(self, t, y, signals, act: Actuation, p):
        raise NotImplementedError

    def update(self, t, y, signals, act: Actuation, p, tc):
        """The controller's state one period ``tc`` later: explicit Euler on :meth:`rates`
        (``x`` is the loop's to set)."""
        rates = self.rates(t, y, signals, act, p)
        own = jax.tree_util.tree_map(lambda c, r: c + tc * r, y._replace(x=None), rates)
        return own._replace(x=y.x)

    def runaway_magnitude(self, y):
        """What grows without bound when the loop escapes: max |x_i| and the controller's
        states (scaled so that a settled loop reads O(|x|))."""
        return jnp.max(self.component_magnitudes(y))

    def component_magnitudes(self, y):
        """|x_i| and the magnitude of each of the controller's states, shape
        (len(component_names(n)),)."""
        leaves = jax.tree_util.tree_leaves(y._replace(x=None))
        return jnp.concatenate([jnp.abs(y.x)] + [jnp.abs(jnp.ravel(v)) for v in leaves])

    def component_names(self, n: int) -> tuple:
        raise NotImplementedError

    def record(self, y, signals) -> dict:
        """The controller's signals a stored trajectory keeps (besides t, x, u, effort)."""
        return {}

    def switching(self, y, signals):
        """Values whose sign changes where the loop's vector field stops being smooth (a
        fractional power's or a sign's argument crossing 0), shape (k,); error-controlled
        steps take a step across such a zero at the step floor, because there the embedded
        error estimate does not hold (docs/numerics.md). None here."""
        return jnp.zeros((0,), jnp.result_type(y.x))

    def gains(self, n: int) -> tuple:
        """The :class:`Gain` s of order ``n`` (empty for the paper's laws)."""
        return ()

    def default_tune(self, n: int) -> tuple:
        """Keys ``fxt tune`` tunes when none are named."""
        return tuple(g.key for g in self.gains(n) if not g.inclusive)
