"""Simulation options: horizon, step, settling band, integrator, dtype, blow-up bound.

One frozen dataclass that validates itself on construction (diffrax's ``__check_init__``
habit), so a bad value is refused before any work starts, by field name. The command line
reads its defaults and choices from here, so they cannot drift.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from fxt_jax.errors import choice, finite_number, require, whole_number
from fxt_jax.sim.integrators import INTEGRATORS

DTYPES = ("float64", "float32")
MAX_STEPS = 50_000_000  # one scan of more steps than this is refused (a typo, not a request)


def default_dtype() -> str:
    """``"float64"`` when ``jax_enable_x64`` is on, else ``"float32"``."""
    return "float64" if jax.config.jax_enable_x64 else "float32"


def n_steps_for(t1: float, dt: float, t0: float = 0.0) -> int:
    """Number of steps N with t0 + N dt = t1; InputError unless dt divides the horizon."""
    require(dt > 0 and math.isfinite(dt), "SimOptions.dt", dt, "must be a positive number")
    require(t1 > t0, "SimOptions.t1", t1, f"must be greater than t0 = {t0!r}")
    ratio = (t1 - t0) / dt
    require(
        ratio <= MAX_STEPS,
        "SimOptions.dt",
        dt,
        f"gives {ratio:.3g} steps over {t1 - t0:g} s; at most {MAX_STEPS:.0e} allowed (a larger "
        "dt or a shorter t1)",
    )
    n = round(ratio)
    require(
        n >= 1 and abs(n * dt - (t1 - t0)) <= 1e-9 * max(1.0, abs(t1 - t0)),
        "SimOptions.dt",
        dt,
        f"does not divide the horizon t1 - t0 = {t1 - t0!r} into whole steps",
    )
    return n


SETTLE_MODES = ("sample", "crossing")
ADAPTIVE = "adaptive"  # error-controlled steps per trajectory (fxt_jax.sim.adaptive)
AUTO = "auto"  # adaptive where it applies, else rk4 (fxt_jax.sim.choice)
INTEGRATOR_CHOICES = (AUTO, *INTEGRATORS, ADAPTIVE)
PAIRS = ("tsit5", "bs3", "dopri5")  # the embedded pairs of fxt_jax.sim.embedded


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """How one closed-loop trajectory is simulated and judged.

    Attributes:
      t1: end of the horizon [s]; t0 + N dt = t1 for a whole number N of steps.
      dt: fixed integration step [s].
      t0: start time [s].
      eps: settling band: settled once max_i |x_i| <= eps for the rest of the horizon.
      integrator: ``"auto"`` (the default: ``"adaptive"`` wherever it applies, ``"rk4"``
        where it does not, :func:`fxt_jax.sim.choice.choose`), ``"rk4"`` or ``"euler"``
        (``fxt_jax.sim.integrators``), or ``"adaptive"``: error-controlled steps per
        trajectory (``fxt_jax.sim.adaptive``; under sampled-data control
        ``fxt_jax.sim.adaptive_sampled``, batches only; docs/numerics.md); ``dt`` is then only
        the spacing of a stored trajectory and the unit of the control period.
      dtype: ``"float64"``, ``"float32"`` or None (float64 when x64 is enabled).
      blowup: a state component beyond this magnitude counts as divergence.
      settle: how the settling time is read off the samples: ``"sample"`` (the first sample
        after the last one outside the band) or ``"crossing"`` (the band crossing located
        between those two samples by log-linear interpolation of max_i |x_i|, so that a
        larger dt does not quantise it; :func:`fxt_jax.sim.metrics.finalize`).
      rtol, atol: with ``integrator="adaptive"``, the relative and absolute tolerance of the
        local error (scaled RMS norm over the loop state and the effort integral).
      pair: with ``"adaptive"``, the embedded Runge-Kutta pair (``"tsit5"``, ``"bs3"``,
        ``"dopri5"``).
      h_min: with ``"adaptive"``, the step floor [s]: a step this small is taken whatever its
        error estimate (where a fractional power makes the field non-Lipschitz, near an error
        variable's zero, no step meets the tolerance; the fixed step is an upper bound on what
        that costs), and a step across a zero of the loop's switching values (an error
        variable, the saturation's kink: ``Controller.switching``) is taken at this size.
      max_steps: with ``"adaptive"``, the most attempted steps of one stored or single
        trajectory (and the rows kept to interpolate a stored one).
    """

    t1: float = 20.0
    dt: float = 1e-3
    t0: float = 0.0
    eps: float = 0.02
    integrator: str = AUTO
    dtype: str | None = None
    blowup: float = 1e6
    settle: str = "sample"
    rtol: float = 1e-7
    atol: float = 1e-7
    pair: str = "dopri5"
    max_steps: int = 10_000
    h_min: float = 1e-3

    def __post_init__(self):
        for name in ("t1", "dt", "t0", "eps", "blowup"):
            object.__setattr__(self, name, finite_number(f"SimOptions.{name}", getattr(self, name)))
        require(self.eps > 0, "SimOptions.eps", self.eps, "must be > 0")
        require(self.blowup > 0, "SimOptions.blowup", self.blowup, "must be > 0")
        # a band at or beyond the blow-up level would call a diverging state settled
        below = f"must be < the blow-up level {self.blowup:g} (eps < blowup)"
        require(self.eps < self.blowup, "SimOptions.eps", self.eps, below)
        choice("SimOptions.integrator", self.integrator, INTEGRATOR_CHOICES)
        for name in ("rtol", "atol", "h_min"):
            object.__setattr__(self, name, finite_number(f"SimOptions.{name}", getattr(self, name)))
        require(self.h_min > 0, "SimOptions.h_min", self.h_min, "must be > 0")
        choice("SimOptions.pair", self.pair, PAIRS)
        # a tolerance of 1 or more accepts any step; an rtol below the rounding cannot be met
        if self.integrator == ADAPTIVE:
            floor = 50 * float(jnp.finfo(self.resolved_dtype).eps)
            require(
                floor <= self.rtol < 1,
                "SimOptions.rtol",
                self.rtol,
                f"must be in [{floor:.1e}, 1) in {self.resolved_dtype} (at least 50 times its "
                "rounding)",
            )
        for name in ("rtol", "atol"):
            value = getattr(self, name)
            require(0 < value < 1, f"SimOptions.{name}", value, "must be in (0, 1)")
        whole_number("SimOptions.max_steps", self.max_steps, 16, MAX_STEPS)
        choice("SimOptions.settle", self.settle, SETTLE_MODES)
        if self.dtype is not None:
            object.__setattr__(
                self, "dtype", choice("SimOptions.dtype", str(_dtype_name(self.dtype)), DTYPES)
            )
        n_steps_for(self.t1, self.dt, self.t0)

    @property
    def n_steps(self) -> int:
        """Number of steps N = (t1 - t0) / dt."""
        return n_steps_for(self.t1, self.dt, self.t0)

    @property
    def resolved_dtype(self) -> str:
        """The dtype name actually used (``dtype`` or the x64 default)."""
        return self.dtype or default_dtype()

    def replace(self, **changes) -> SimOptions:
        """A validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """JSON-ready fields (dtype resolved; the adaptive-step fields only when adaptive)."""
        d = dataclasses.asdict(self) | {"dtype": self.resolved_dtype}
        if self.integrator not in (ADAPTIVE, AUTO):
            for name in ("rtol", "atol", "pair", "max_steps", "h_min"):
                d.pop(name)
        return d


# the horizon of every command that judges many trajectories (montecarlo, falsify, region,
# compare, the tuner's held-out check): 10 s, twice the slowest settling time of the sets
# shipped here; a single ``simulate`` keeps the paper's 20 s (``SimOptions()``)
ANALYSIS_OPTIONS = SimOptions(t1=10.0)


def _dtype_name(dtype) -> str:
    """``"float64"`` for jnp.float64, np.dtype('float64') or the string."""
    import numpy as np

    try:
        return np.dtype(dtype).name
    except TypeError:
        return str(dtype)


TAIL_FRACTION = 0.9  # Summary.tail_max covers t >= t0 + 0.9 (t1 - t0)


class Clock(NamedTuple):
    """The traced numbers of a scan, in its dtype: t_k = t0 + k dt; the metrics' band eps; the
    blow-up bound; the start of the tail over which ``tail_max`` is taken; 1 where the settling
    time is located at the band crossing (``SimOptions.settle``), else 0."""

    dt: jnp.ndarray
    t0: jnp.ndarray
    eps: jnp.ndarray
    blowup: jnp.ndarray
    tail_start: jnp.ndarray
    crossing: jnp.ndarray


def clock(options: SimOptions, dtype=None) -> Clock:
    """The :class:`Clock` of ``options`` in ``dtype`` (default: the options' own)."""
    dtype = jnp.dtype(dtype or options.resolved_dtype)
    dt, t0, eps, blowup = (
        jnp.asarray(v, dtype) for v in (options.dt, options.t0, options.eps, options.blowup)
    )
    crossing = jnp.asarray(options.settle == "crossing")
    return Clock(dt, t0, eps, blowup, t0 + (TAIL_FRACTION * options.n_steps) * dt, crossing)
