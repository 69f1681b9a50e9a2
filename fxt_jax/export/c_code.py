"""The C export: one header-only C99 controller, ``<prefix>_controller.h``.

No allocation, no I/O, no globals (constants live in macros and in ``static const`` arrays
inside functions), only ``<math.h>``. ``FXT_REAL`` is double, or float with
``FXT_USE_FLOAT`` 1 (then expf/logf/fabsf). The code is the numpy
:class:`fxt_jax.export.controller.Controller` line by line, with the same constants
(:func:`fxt_jax.export.controller.gains`) printed as shortest round-trip float64 literals, so
that in double it computes the same numbers as the JAX sampled-data loop up to the rounding
of exp and log.

A baseline set (``pid``, ``adrc``, ``sta``) gets its own header with the same API and
conventions (:mod:`fxt_jax.export.c_baselines`).

The templates are written with the default prefix (``fxt_``, ``FXT_``); :func:`renamed`
substitutes another, so two exported controllers can live in one program.
"""

from __future__ import annotations

import numpy as np

from fxt_jax.errors import InputError
from fxt_jax.export.c_header import HEADER
from fxt_jax.export.c_programs import STATE_READERS, TEST_SOURCE, TIME_SOURCE
from fxt_jax.export.c_text import (  # noqa: F401 (re-exported)
    PREFIX_RULE,
    check_prefix,
    delay_text,
    literal,
    real_array,
    renamed,
)
from fxt_jax.export.controller import BASELINE_KINDS, gains

REALS = ("double", "float")
#: (smallest normal magnitude, largest finite magnitude) of each C real type
REAL_RANGE = {
    "double": (2.2250738585072014e-308, 1.7976931348623157e308),
    "float": (1.1754943508222875e-38, 3.4028234663852886e38),
}


def _baked(params, control_period) -> list:
    """(set key, what, values, whether a tiny nonzero value matters) of every number the
    header bakes in, from the parameter set (the control period and the limit aside)."""
    if params.controller in BASELINE_KINDS:
        from fxt_jax.export.baselines import baseline_gains

        g = baseline_gains(params, control_period)
        derived = [g.k] + ([] if g.ad is None else [g.ad, g.bd]) + [[g.kb_over_ki]]
        return [(f"gains.{k}", f"gains.{k}", [v], True) for k, v in g.gains.items()] + [
            (
                "gains",
                "a constant derived from the gains",
                np.ravel(np.concatenate([np.ravel(d) for d in derived])),
                False,
            )
        ]
    g = gains(params)
    user = ("psi", "ell", "chi_hat0", "gamma", "delta", "kappa", "psi_hat0")
    found = [(k, k, np.ravel(getattr(params, k)), True) for k in user]
    found += [
        ("mu", "mu * psi", [np.float64(g.mu) * np.float64(g.psi)], True),
        ("observer_damping", "observer_damping", g.damping, True),
        ("fuzzy.centers", "fuzzy.centers", g.centers, True),
        ("fuzzy.width", "2 width^2", [g.two_width_sq], True),
        ("beta", "2^(3 beta - 2)", [g.exp2], False),
        (
            "b",
            "the powers of b and beta",
            np.concatenate([g.tau, g.inv_tau, g.drive_power, g.fxt_power]),
            False,
        ),
    ]
    return found


def check_real_range(params, control_period, u_max, real: str) -> None:
    """InputError unless every number the header bakes in is one ``real`` holds: finite, and
    a nonzero control period, limit or parameter of the set at least the smallest normal
    magnitude (a float limit of 1e-300 would be 0, one of 1e300 infinite). The field is
    ``scenario.control_period``, ``scenario.u_max`` or ``params.<key of the set>``."""
    lo, hi = REAL_RANGE[real]
    allowed = f"{real} holds 0 and {lo:.4g} <= |v| <= {hi:.4g}"
    for field, value in (("scenario.control_period", control_period), ("scenario.u_max", u_max)):
        if value is not None and not lo <= abs(float(value)) <= hi:
            raise InputError(
                field, float(value), f"must be in [{lo:.4g}, {hi:.4g}] for --real {real}"
            )
    for key, what, values, tiny_matters in _baked(params, control_period):
        for v in np.asarray(values, np.float64).ravel():
            if abs(v) > hi or (tiny_matters and 0 < abs(v) < lo):
                raise InputError(
                    f"params.{key}",
                    float(v),
                    f"{what} = {float(v):g} is beyond --real {real}: {allowed}",
                )


def int_array(values) -> str:
    return ", ".join(str(int(v)) for v in values)


#: the values that hold symbols of the default prefix (renamed with the template)
_CODE = (
    "DELAY_TEXT",
    "TAU",
    "INV_TAU",
    "DRIVE_POWER",
    "ETA_POWER",
    "KAPPA",
    "GAMMA",
    "DELTA",
    "DAMPING",
    "CENTERS_LIST",
    "PSI_HAT0",
)


def header(
    params,
    control_period,
    *,
    u_max=None,
    anti_windup=True,
    real="double",
    prefix="fxt",
    source="a parameter set",
    version="unknown",
    delay=0,
) -> str:
    """The text of ``<prefix>_controller.h`` for ``params`` (module docstring).

    Args:
      params: the :class:`~fxt_jax.params.ParamSet` (gains, fuzzy layout, controller kind).
      control_period: Tc [s], baked in as ``FXT_TC``.
      u_max: the actuator limit (``FXT_U_MAX``), or None (``FXT_LIMITED`` 0).
      anti_windup: with a limit, the anti-windup weight.
      real: ``"double"`` or ``"float"``, the default of ``FXT_REAL``.
      prefix: the symbol prefix (``fxt``: ``fxt_step``, ``FXT_N``, ...).
      source, version: recorded in the header's comment.
      delay: d, the control periods from ``fxt_step``'s return to the actuator (``FXT_DELAY``;
        docs/rig.md).
    """
    if real not in REALS:
        raise InputError("real", real, f"must be one of {', '.join(REALS)}")
    check_prefix(prefix)
    if params.controller in BASELINE_KINDS:
        from fxt_jax.export import c_baselines

        return c_baselines.header(
            params,
            control_period,
            u_max=u_max,
            anti_windup=anti_windup,
            real=real,
            prefix=prefix,
            source=source,
            version=version,
            delay=delay,
        )
    g = gains(params)
    offsets = np.concatenate([[0], np.cumsum(g.rules)[:-1]])
    limited = u_max is not None
    values = {
        "FILE": f"{prefix}_controller.h",
        "VERSION": version,
        "SOURCE": source.replace("*/", "* /"),
        "KIND": "fixed-time (52)" if g.fixed_time else "finite-time (Section 4)",
        "N": str(g.n),
        "RULES_TEXT": f"{'grid' if g.grid else 'shared'} ({'+'.join(map(str, g.rules))})",
        "TC": f"{float(control_period):g}",
        "TC_LIT": literal(control_period),
        "LIMIT_TEXT": (
            f"|u| <= {float(u_max):g}, anti-windup {'on' if anti_windup else 'off'}"
            if limited
            else "no actuator limit"
        ),
        "REAL_NOTE": "" if real == "double" else " (this export: float)",
        "USE_FLOAT": "1" if real == "float" else "0",
        "LIMITED": "1" if limited else "0",
        "U_MAX_LIT": literal(u_max if limited else 0.0),
        "ANTI_WINDUP": "1" if (limited and anti_windup) else "0",
        "DELAY": str(int(delay)),
        "DELAY_TEXT": delay_text(delay),
        "FIXED_TIME": "1" if g.fixed_time else "0",
        "GRID": "1" if g.grid else "0",
        "CENTERS": str(len(g.centers)),
        "RULES_TOTAL": str(sum(g.rules)),
        "PSI": literal(g.psi),
        "ELL": literal(g.ell),
        "MU_PSI": literal(np.float64(g.mu) * np.float64(g.psi)),
        "EXP2": literal(g.exp2),
        "TWO_W2": literal(g.two_width_sq),
        "CHI_HAT0": literal(g.chi_hat0),
        "TAU": real_array(g.tau),
        "INV_TAU": real_array(g.inv_tau),
        "DRIVE_POWER": real_array(g.drive_power),
        "ETA_POWER": real_array(g.fxt_power),
        "KAPPA": real_array(g.kappa),
        "GAMMA": real_array(g.gamma),
        "DELTA": real_array(g.delta),
        "DAMPING": real_array(g.damping),
        "RULES": int_array(g.rules),
        "OFFSETS": int_array(offsets),
        "CENTERS_LIST": real_array(g.centers),
        "PSI_HAT0": real_array(g.psi_hat0),
    }
    text = renamed(HEADER, prefix)  # the symbols first: a value (a path) is never renamed
    for key, value in values.items():
        text = text.replace(f"@{key}@", renamed(value, prefix) if key in _CODE else value)
    return text


def golden_test_source(prefix: str = "fxt", controller: str = "fixed-time") -> str:
    """``test_<prefix>_controller.c`` (:mod:`fxt_jax.export.c_programs`) for ``controller``'s
    state columns."""
    count, names, body = STATE_READERS.get(controller, STATE_READERS["paper"])
    text = TEST_SOURCE.replace("@STATES@", count).replace("@STATE_NAMES@", names)
    return renamed(text.replace("@STATE_BODY@", body), prefix)


def time_source(prefix: str = "fxt") -> str:
    """``time_<prefix>_controller.c`` (:mod:`fxt_jax.export.c_programs`)."""
    return renamed(TIME_SOURCE, prefix)
