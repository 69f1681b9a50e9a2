"""Library field names -> the flags the user typed, and one-line error messages.

A library :class:`~fxt_jax.errors.InputError` names a field (``SimOptions.dt``,
``Sampling.r1``, ``scenario.m``); :func:`flag_message` says it in the terms of the command
line: the flag (or, for a scenario file's knob, the file and the key), the value and the
rule that applies.
"""

from __future__ import annotations

import json
import math

from fxt_jax.errors import InputError

FLOAT32_MAX = 3.4028234663852886e38

_FLAG_OF_FIELD = {
    "count": "--n",
    "n_bins": "--bins",
    "Sampling.path": "--x0-file",
    "Sampling.per_axis": "--grid",
    "Sampling.r0": "--ball",
    "TuneConfig.tune": "--tune",
    "TuneConfig.n": "--n",
    "TuneConfig.keep_damping_ratio": "--free-damping",
}
# flags that take no value: their message shows none (``--free-damping: applies only ...``)
SWITCHES = ("--no-anti-windup", "--free-damping")


def periods(text: str):
    """argparse type of a count of control periods (``--delay``): a whole number as an int, so
    that a message echoes what was typed (``101``, not ``101.0``); anything else as a float,
    which the rig's check refuses naming the flag."""
    value = float(text)
    return int(value) if value.is_integer() and abs(value) < 2**53 else value


# the scenario knobs a flag of its own sets (add_scenario_flags)
KNOB_FLAGS = {
    "u_max": "--u-max",
    "anti_windup": "--no-anti-windup",
    "control_period": "--control-period",
    "noise": "--noise",
    "delay": "--delay",
    "quantization": "--quantization",
    "actuator_lag": "--actuator-lag",
}


def flag_for(field: str, args=None) -> str:
    """The flag that sets library field ``field`` (``SimOptions.dt`` -> ``--dt``); a
    scenario knob's flag where the user set it with one (``--u-max``), else ``--scenario``."""
    if field in _FLAG_OF_FIELD:
        return _FLAG_OF_FIELD[field]
    if field == "Sampling.r1":
        return getattr(args, "sampling_flag", "--box")
    head, _, knob = field.partition(".")
    if head == "perturb":
        return "--perturb"
    if head == "scenario":
        return KNOB_FLAGS[knob] if knob in getattr(args, "knob_flags", ()) else "--scenario"
    name = field.split(".")[-1] if "." in field else field
    return "--" + name.replace("_", "-")


def flag_message(exc: InputError, args=None) -> str:
    """One line for ``exc`` in the terms of the command line: the flag, the value and the
    rule; for a knob of a scenario file (or a built-in scenario), the file and the key
    (``--scenario s.json: key "m" = -1: must be > 0 (m is positive)``)."""
    if not exc.field:
        return str(exc)
    if exc.field.isupper():  # a positional argument (fxt compare's SET)
        return f"{exc.field} {exc.value}: {exc.allowed}"
    flag = flag_for(exc.field, args)
    if flag in SWITCHES:  # a switch: it has no value to show
        return f"{flag}: {exc.allowed}"
    head, dot, knob = exc.field.partition(".")
    if head == "perturb" and knob:  # the constant and its spread, as typed
        return f"--perturb {knob}={exc.value}: {exc.allowed}"
    if head == "scenario" and dot and flag == "--scenario":  # a key of the file, even ""
        source = getattr(args, "scenario", None) or "(the scenario)"
        return f"--scenario {source}: key {json.dumps(knob)} = {_short(exc.value)}: {exc.allowed}"
    value = as_typed(exc.value, getattr(args, "typed", {}).get(flag))
    return f"{flag} {value if value != '' else repr('')}: {exc.allowed}"


def typed_values(tokens) -> dict:
    """``--flag`` -> the text typed for it (``--flag V`` or ``--flag=V``; the last one given),
    which a message echoes instead of the number argparse made of it."""
    typed = {}
    for i, token in enumerate(tokens):
        name, eq, value = token.partition("=")
        if not token.startswith("--"):
            continue
        if eq:
            typed[name] = value
        elif i + 1 < len(tokens) and not tokens[i + 1].startswith("--"):  # not a switch
            typed[name] = tokens[i + 1]
    return typed


def as_typed(value, text: str | None):
    """``text`` where it is what the number ``value`` was read from (``-1`` rather than
    ``-1.0``, ``1e400`` rather than ``inf``, ``0`` rather than ``0.0``) or what the text
    ``value`` was made of (``--tune paper``, not the keys it stands for), else ``value``."""
    if text is not None and isinstance(value, str):
        return text
    if text is None or not isinstance(value, float):
        return value
    try:
        number = float(text)
    except ValueError:
        return value
    same = number == value or (math.isnan(number) and math.isnan(value))
    return text.strip() if same else value


def _short(value) -> str:
    """``value`` as JSON-like text, cut at 60 characters."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def set_blamed(message: str, assignments) -> str | None:
    """The ``--set KEY=VALUE`` that a parameter-set error ``message`` (which starts with the
    key it is about) blames, or None when the key was not set on the command line."""
    for item in assignments or ():
        key = item.split("=", 1)[0].strip()
        if message == key or message.startswith((f"{key} ", f"{key}:")):
            return f"--set {item.strip()}"
    return None


def beyond_float32(d: dict, prefix: str = ""):
    """``(key, value)`` of the first finite number of a parameter dict (nested objects and
    lists included) that float32 cannot hold, or None."""
    for key, value in d.items():
        if isinstance(value, dict):
            found = beyond_float32(value, f"{prefix}{key}.")
            if found:
                return found
            continue
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if isinstance(v, float) and not math.isfinite(v):
                continue  # the schema says "must be finite"
            if abs(v) > FLOAT32_MAX:
                return f"{prefix}{key}", v
    return None


def float32_message(found, assignments, origin: str) -> str:
    """One line for a number (``found`` = (key, value)) that float32 cannot hold."""
    key, value = found
    return (
        f"{set_blamed(key, assignments) or origin}: {key} holds {value:g}, beyond float32's "
        f"range (|v| <= {FLOAT32_MAX:.4g}); use --dtype float64 or a smaller value"
    )


def check_horizon(t1, dt, t0: float = 0.0) -> None:
    """InputError naming ``SimOptions.t1`` (``--t1``) and its range when the horizon at step
    ``dt`` is more steps than one scan takes (for a --t1 typed beside the default --dt)."""
    from fxt_jax.sim.options import MAX_STEPS

    steps = (t1 - t0) / dt if math.isfinite(t1) and math.isfinite(dt) and dt > 0 else 0.0
    if steps > MAX_STEPS:
        raise InputError(
            "SimOptions.t1",
            t1,
            f"must be in ({t0:g}, {t0 + MAX_STEPS * dt:g}] s at dt = {dt:g} (at most "
            f"{MAX_STEPS:.0e} steps; a larger --dt allows a longer horizon)",
        )
