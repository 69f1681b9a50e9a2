"""``modelDescription.xml`` of the exported FMU (:mod:`fxt_jax.export.fmu`): its variables,
units and descriptions, from the export's parameter set."""

from __future__ import annotations

from typing import NamedTuple
from xml.sax.saxutils import quoteattr

import numpy as np

from fxt_jax.export import golden
from fxt_jax.export.c_text import literal
from fxt_jax.export.controller import BASELINE_KINDS

PLANT_UNITS = {"one-link-arm": (("rad", "rad/s"), "N.m")}
#: FMI 2 base-unit exponents of every unit used
UNIT_DEFINITIONS = {
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
}
#: what each number of a paper-law set is (the schema's words, fxt_jax.params.schema)
PAPER_GAINS = {
    "psi": "psi in (20), (52), (54)",
    "ell": "ell in (20), (52), (54)",
    "mu": "mu in (54), the leakage of chi_hat",
    "b": "tau_(i+1) = tau_i + b, eq. (15)",
    "beta": "eta = beta (2 - b), below (21)",
    "chi_hat0": "chi_hat(0)",
    "gamma": "gamma_{i} in (21)/(31)/(45)/(53)",
    "delta": "delta_{i} of observer {i}, (22)/(32)/(43)/(51)",
    "observer_damping": "damping k_{i} (y_{i} - phi_{i}) added to phi_{i}'",
    "kappa": "step gain kappa_{i} on the feedback of virtual control {i} (of u for i = n)",
    "psi_hat0": "Psi_hat_{i}(0)",
    "fuzzy.width": "Gaussian membership width w: exp(-(y - c)^2 / (2 w^2))",
    "fuzzy.centers": "Gaussian membership centre c_{i} (eq. 11)",
}
#: what each state column is
STATE_MEANING = {
    "psi_hat": "Psi_hat_{i}, the disturbance observer's estimate",
    "phi": "phi_{i}, the observer's estimate of y_{i}",
    "chi_hat": "chi_hat, the adaptive gain of (54)",
    "theta_norm": "||theta_hat_{i}||, the norm of the fuzzy weights of layer {i}",
    "z": "z, the integral of y_1",
    "zhat": "zhat_{i}, the extended state observer (zhat_(n+1): the total disturbance)",
    "v": "v, the super-twisting integral term",
}


class Variable(NamedTuple):
    """One ScalarVariable of modelDescription.xml."""

    name: str
    vr: int
    type: str  # "Real" or "Boolean"
    causality: str
    variability: str
    description: str
    start: object = None  # float, bool or None (initial="calculated")
    unit: str | None = None
    feedthrough: bool = True  # an output that depends on every input (else on none)


def parameters(params, control_period, u_max) -> list[tuple]:
    """(name, value, unit, description) of the FMU's Real parameters, in value-reference
    order: Tc, u_max (with a limit), then the set's gains under their keys."""
    _, u_unit = PLANT_UNITS.get(params.plant, (None, None))
    out = [("Tc", float(control_period), "s", "control period: the FMU's communication step")]
    if u_max is not None:
        out.append(("u_max", float(u_max), u_unit, "actuator limit: u = clip(u_command, +-u_max)"))
    if params.controller in BASELINE_KINDS:
        from fxt_jax.model.registry import get_controller

        meaning = {g.key: g.meaning for g in get_controller(params.controller).gains(params.n)}
        return out + [
            (f"gains.{k}", float(v), None, meaning.get(k, k)) for k, v in params.gains.items()
        ]
    fields = {k: getattr(params, k) for k in PAPER_GAINS if not k.startswith("fuzzy.")}
    fields["fuzzy.width"], fields["fuzzy.centers"] = params.width, params.centers
    for key, value in fields.items():
        values = np.asarray(value, np.float64)
        if values.ndim == 0:
            out.append((key, float(values), None, PAPER_GAINS[key]))
        else:
            out += [
                (f"{key}[{i + 1}]", float(v), None, PAPER_GAINS[key].format(i=i + 1))
                for i, v in enumerate(values)
            ]
    return out


def variables(params, control_period, u_max, anti_windup, delay=0) -> list[Variable]:
    """The FMU's variables in value-reference order (module docstring)."""
    n = params.n
    y_units, u_unit = PLANT_UNITS.get(params.plant, ((None,) * n, None))
    where = "the units of the plant model" if u_unit is None else None
    out = [
        Variable(
            f"y[{i + 1}]",
            1 + i,
            "Real",
            "input",
            "continuous",
            f"x_{i + 1} of {params.plant}, measured at the communication point"
            + (f" ({where})" if where else ""),
            float(np.asarray(params.x0, np.float64)[i]),
            y_units[i],
        )
        for i in range(n)
    ]
    limit = "clipped at +-u_max" if u_max is not None else "no actuator limit"
    when = (
        f"the command to send at t, for [t + {delay} Tc, t + {delay + 1} Tc) after the rig's "
        f"delay of {delay} periods"
        if delay
        else "the control to hold over [t, t + Tc)"
    )
    out += [
        Variable("u", n + 1, "Real", "output", "discrete", f"{when} ({limit})", unit=u_unit),
        Variable(
            "u_command",
            n + 2,
            "Real",
            "output",
            "discrete",
            "the commanded control before the limit",
            unit=u_unit,
        ),
        Variable("saturated", n + 3, "Boolean", "output", "discrete", "|u_command| > u_max"),
    ]
    if delay:
        what = f"the control acting over [t, t + Tc): u of {delay} periods earlier (0 before)"
        out.append(
            Variable("u_acting", n + 4, "Real", "output", "discrete", what, None, u_unit, False)
        )
    vr = n + 4 + bool(delay)
    for name, value, unit, description in parameters(params, control_period, u_max):
        out.append(Variable(name, vr, "Real", "parameter", "fixed", description, value, unit))
        vr += 1
    if u_max is not None:
        out.append(
            Variable(
                "anti_windup",
                vr,
                "Boolean",
                "parameter",
                "fixed",
                "anti-windup on while saturated",
                bool(anti_windup),
            )
        )
        vr += 1
    for name, width in golden.state_layout(params.controller, n):
        meaning = STATE_MEANING[name]
        if width is None:
            out.append(Variable(f"state.{name}", vr, "Real", "local", "discrete", meaning))
            vr += 1
            continue
        for i in range(width):
            unit = y_units[i] if name == "phi" else None  # phi_i estimates y_i
            text = meaning.format(i=i + 1)
            out.append(
                Variable(
                    f"state.{name}[{i + 1}]", vr, "Real", "local", "discrete", text, None, unit
                )
            )
            vr += 1
    return out


def _scalar(v: Variable) -> str:
    attrs = f'name={quoteattr(v.name)} valueReference="{v.vr}" causality="{v.causality}"'
    attrs += f' variability="{v.variability}"'
    if v.causality == "parameter":
        attrs += ' initial="exact"'
    elif v.causality in ("output", "local"):
        attrs += ' initial="calculated"'
    attrs += f" description={quoteattr(v.description)}"
    inner = []
    if v.unit:
        inner.append(f"unit={quoteattr(v.unit)}")
    if v.start is not None:
        start = ("true" if v.start else "false") if v.type == "Boolean" else literal(v.start)
        inner.append(f'start="{start}"')
    return (
        f"    <ScalarVariable {attrs}>\n      <{v.type} {' '.join(inner)}/>\n    </ScalarVariable>"
    )


def model_description(
    variables_: list[Variable],
    *,
    model_identifier: str,
    guid: str,
    description: str,
    version: str,
    sources: list[str],
    control_period: float,
    stop_time: float,
) -> str:
    """modelDescription.xml (FMI 2.0, Co-Simulation only)."""
    index = {v.name: k + 1 for k, v in enumerate(variables_)}
    inputs = " ".join(str(index[v.name]) for v in variables_ if v.causality == "input")
    outputs = [v for v in variables_ if v.causality == "output"]
    unknowns = "\n".join(
        f'      <Unknown index="{index[v.name]}" dependencies="{inputs if v.feedthrough else ""}"/>'
        for v in outputs
    )
    units = sorted({v.unit for v in variables_ if v.unit})
    unit_xml = "\n".join(
        f"    <Unit name={quoteattr(u)}><BaseUnit "
        + " ".join(f'{k}="{e}"' for k, e in UNIT_DEFINITIONS[u].items())
        + "/></Unit>"
        for u in units
    )
    files = "\n".join(f"      <File name={quoteattr(f)}/>" for f in sources)
    scalars = "\n".join(_scalar(v) for v in variables_)
    experiment = f'stopTime="{literal(stop_time)}" stepSize="{literal(control_period)}"'
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName={quoteattr(model_identifier)}
  guid="{guid}"
  description={quoteattr(description)}
  generationTool={quoteattr(f"fxt export (fxt-jax {version})")}
  variableNamingConvention="structured"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier={quoteattr(model_identifier)}
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="false"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false">
    <SourceFiles>
{files}
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{unit_xml}
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="a call refused, with why"/>
  </LogCategories>
  <DefaultExperiment startTime="0" {experiment}/>
  <ModelVariables>
{scalars}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
    <InitialUnknowns>
{unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def reference_clashes(fmu_path) -> list[str]:
    """The variables of the FMU's ``modelDescription.xml`` that share a value reference with
    another variable of their type (empty: none). FMI 2.0 reads such a pair as aliases, one
    value; this wrapper declares none, so each is a description that is not the export's
    (FMPy's validator accepts it)."""
    import zipfile
    from xml.etree import ElementTree

    with zipfile.ZipFile(fmu_path) as zf:
        try:
            root = ElementTree.fromstring(zf.read("modelDescription.xml"))
        except (KeyError, ElementTree.ParseError):  # none, or no XML: FMPy's checks say so
            return []
    seen, clashes = {}, []
    for var in root.iter("ScalarVariable"):
        kind = next((child.tag for child in var), "?")
        key = (kind, var.get("valueReference"))
        if key in seen:
            clashes.append(
                f"variable {var.get('name')!r} has the valueReference {key[1]} of "
                f"{seen[key]!r} ({kind}): the wrapper declares no aliases"
            )
        seen.setdefault(key, var.get("name"))
    return clashes
