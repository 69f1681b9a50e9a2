"""The C wrapper that makes an exported header an FMI 2.0 Co-Simulation FMU (``fxt export
--fmu``; :mod:`fxt_jax.export.fmu` writes the rest of the FMU).

One wrapper for every controller the export covers (the paper's laws, ``pid``, ``adrc``,
``sta``, any n): it calls only ``fxt_init`` and ``fxt_step``, whose API is the same for all
of them. What differs per export is data: the parameters' names and values, the start
values of y, and which of the controller's state variables are shown (the golden test
program's own reader, :data:`fxt_jax.export.c_programs.STATE_READERS`, so the FMU shows
the state the golden file records).

The semantics (docs/fmu.md): at a communication point t_k = t_0 + k Tc the importer sets
y, reads u (``fxt_step``'s return, for [t_k, t_k + Tc), or with a delay of d periods the
command to send, for [t_(k+d), t_(k+d+1)): direct feedthrough), ``u_command``, ``saturated``
and, with a delay, ``u_acting`` (the control for [t_k, t_k + Tc), no direct feedthrough),
and ``fmi2DoStep(t_k, Tc)`` advances the controller's state by that one period.
``fxt_step`` computes u and the next state together, so reading u steps a copy of
the state; ``fmi2DoStep`` keeps the copy. The y of initialisation (or the start values)
initialise the controller as ``fxt_init`` does. A communication step other than Tc is
refused with ``fmi2Error`` and a log message. The source is ``templates/fmu.c``, written
with the default prefix and renamed like the header (:func:`fxt_jax.export.c_code.renamed`).
"""

from __future__ import annotations

from importlib import resources

from fxt_jax.export.c_programs import STATE_READERS
from fxt_jax.export.c_text import literal, renamed


def _template() -> str:
    """The wrapper's C source with the default prefix (``templates/fmu.c``, package data)."""
    return (resources.files("fxt_jax.export") / "templates" / "fmu.c").read_text()


def fmu_source(
    prefix: str,
    controller: str,
    *,
    guid: str,
    control_period: float,
    parameters: list,
    y_start,
    version: str = "unknown",
) -> str:
    """The wrapper's C source for one export.

    Args:
      prefix: the export's symbol prefix (the header is ``<prefix>_controller.h``).
      controller: its kind (``fixed-time``, ``finite-time``, ``pid``, ``adrc``, ``sta``):
        which state reader of the golden test the FMU uses.
      guid: the FMU's GUID (modelDescription.xml's).
      control_period: Tc [s].
      parameters: (name, value) of the Real parameters, in value-reference order.
      y_start: the start values of y (n,).
    """
    count, names, body = STATE_READERS.get(controller, STATE_READERS["paper"])
    values = {
        "FILE": f"{prefix}_fmu.c",
        "HEADER": f"{prefix}_controller.h",
        "VERSION": version,
        "GUID": guid,
        "TC": literal(control_period),
        "PARAMS": str(len(parameters)),
        "STATES": count,
        "PARAM_NAMES": ", ".join(f'"{name}"' for name, _ in parameters),
        "PARAM_VALUES": ", ".join(literal(value) for _, value in parameters),
        "Y_START": ", ".join(literal(v) for v in y_start),
        "STATE_NAMES": names,
        "STATE_BODY": body,
    }
    text = renamed(_template(), prefix)
    for key, value in values.items():
        renames = key in ("STATES", "STATE_BODY")  # C code of the default prefix
        text = text.replace(f"@{key}@", renamed(value, prefix) if renames else value)
    return text
