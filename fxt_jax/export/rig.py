"""What a rig adds around an exported controller (docs/rig.md, docs/export.md): a transport
delay of whole control periods, measurement quantization and a first-order actuator lag.

Only the delay is the controller's business: its laws must be fed the control that acts,
which is the one it sent d periods earlier, so the exported controller keeps the last d
commands it sent (``FXT_DELAY``, ``Controller(delay=d)``). Quantization (the encoder) and the
lag (the drive) live in the plant's world: the export's golden runs and closed loops apply
them to the plant, and the controller never sees them but through its measurements.

:class:`Rig` carries the three values through the golden runs (``fxt_jax.export.golden``),
the closed loop (``fxt_jax.export.closed_loop``) and the manifest (``export.json``'s
``rig``); :func:`rig_of` takes them from a scenario (``fxt export --scenario``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fxt_jax.errors import InputError


class Rig(NamedTuple):
    """A rig's delay d (control periods), quantization steps q (one per state, 0: none; None:
    no quantization) and actuator lag tau [s] (None: none)."""

    delay: int = 0
    quantization: tuple | None = None
    actuator_lag: float | None = None

    def knobs(self) -> dict:
        """The scenario knobs of the rig (docs/rig.md), only those that act."""
        knobs = {"delay": self.delay} if self.delay else {}
        if self.quantization is not None:
            knobs["quantization"] = list(self.quantization)
        if self.actuator_lag is not None:
            knobs["actuator_lag"] = self.actuator_lag
        return knobs

    def world(self, dtype) -> dict:
        """The traced World values the rig's quantization and lag need (``World._replace``)."""
        values = {}
        if self.quantization is not None:
            values["quantization"] = np.asarray(self.quantization, dtype)
        if self.actuator_lag is not None:
            values["actuator_lag"] = np.asarray(self.actuator_lag, dtype)
        return values

    def measured(self, x) -> np.ndarray:
        """What the encoder reports of the state ``x`` (..., n): q_i round(x_i / q_i) where
        q_i > 0 (round half to even), x_i elsewhere, as ``fxt_jax.sim.rig.quantized``."""
        x = np.asarray(x, np.float64)
        if self.quantization is None:
            return x
        q = np.asarray(self.quantization, np.float64)
        step = np.where(q > 0, q, 1.0)
        return np.where(q > 0, step * np.round(x / step), x)

    def as_dict(self) -> dict:
        """The manifest's ``rig`` (``export.json``)."""
        q = self.quantization
        return {
            "delay": int(self.delay),
            "quantization": None if q is None else [float(v) for v in q],
            "actuator_lag": None if self.actuator_lag is None else float(self.actuator_lag),
        }

    @classmethod
    def from_dict(cls, d: dict | None) -> Rig:
        """The Rig of a manifest's ``rig`` (None, an export written before it: no rig)."""
        if d is None:
            return cls()
        q = d.get("quantization")
        return cls(int(d["delay"]), None if q is None else tuple(q), d.get("actuator_lag"))


def _upper(value) -> float:
    """A fixed value, or a drawn one's upper end (``{"uniform": [lo, hi]}``: hi)."""
    return float(next(iter(value.values()))[1]) if isinstance(value, dict) else float(value)


def rig_of(knobs: dict, n: int) -> Rig:
    """The Rig of a scenario's ``knobs`` for a plant of order ``n`` (checked by
    ``ScenarioSpec.check`` first). The delay must be one whole number (the controller is
    built for it): a drawn delay is InputError on ``scenario.delay``. A drawn quantization
    step or lag is taken at its range's upper end (the coarsest encoder, the slowest drive of
    the range): the golden runs are one world, and any one checks the same controller."""
    delay = knobs.get("delay", 0)
    if isinstance(delay, dict):
        raise InputError(
            "scenario.delay",
            delay,
            "the exported controller is built for one delay: give a whole number of periods "
            "(--delay D)",
        )
    q = knobs.get("quantization", 0)
    entries = q if isinstance(q, list) else [q]
    steps = [_upper(v) for v in (entries * n if len(entries) == 1 else entries)]
    lag = _upper(knobs.get("actuator_lag", 0))
    return Rig(
        int(delay),
        tuple(steps) if any(steps) else None,
        lag if lag > 0 else None,
    )
