"""The files of ``fxt export``, written into a folder that appears whole or not at all.

``DIR/<prefix>_controller.h`` (:mod:`fxt_jax.export.c_code`), ``DIR/golden.txt``
(:mod:`fxt_jax.export.golden`), ``DIR/test_<prefix>_controller.c`` and
``DIR/time_<prefix>_controller.c`` (:mod:`fxt_jax.export.c_programs`), ``DIR/README.md``
(the API, the units, what is and is not included), ``DIR/export.json`` (what was
exported, how, and the JAX runs' metrics; ``fxt export --check`` reads it) and, with
``--fmu``, ``DIR/<prefix>.fmu`` (:mod:`fxt_jax.export.fmu`).
"""

from __future__ import annotations

import os
from typing import NamedTuple

from fxt_jax.errors import InputError
from fxt_jax.export import c_code, golden
from fxt_jax.export.controller import BASELINE_KINDS, gains
from fxt_jax.export.readme_baselines import (
    TOLERANCES,
    UNITS,
    baseline_readme,
    files_and_api,
    fmu_section,
    rig_section,
    step_returns,
)
from fxt_jax.export.rig import Rig
from fxt_jax.io.files import staged_output, write_atomic, write_json
from fxt_jax.params.schema import to_dict
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim.options import SimOptions


class Export(NamedTuple):
    """What :func:`write_export` wrote: the folder, its file names, the golden runs, the
    manifest (``export.json``) and, with a limit, whether the runs reach it
    (:class:`~fxt_jax.export.golden.Saturation`; None without a limit)."""

    directory: str
    files: list
    runs: list
    manifest: dict
    saturation: golden.Saturation | None = None
    fmu: object = None  # fxt_jax.export.fmu.FMUBuild with fmu=True


def file_names(prefix: str, fmu: bool = False) -> dict:
    """The files of an export by role (``fmu`` with ``--fmu`` only)."""
    names = {
        "header": f"{prefix}_controller.h",
        "golden": "golden.txt",
        "test": f"test_{prefix}_controller.c",
        "timing": f"time_{prefix}_controller.c",
        "readme": "README.md",
        "manifest": "export.json",
    }
    return {**names, "fmu": f"{prefix}.fmu"} if fmu else names


def validate(params, control_period, u_max, anti_windup, real, prefix, options=None, rig=Rig()):
    """The golden runs' SimOptions (float64) when every export argument is usable; InputError
    naming the field otherwise (nothing computed, nothing written): a rig's knobs as a
    scenario's (``scenario.delay``: a whole number of periods, fewer than the horizon has)."""
    options = (options or SimOptions(t1=10.0)).replace(dtype="float64")
    c_code.check_prefix(prefix)
    if real not in c_code.REALS:
        raise InputError("real", real, f"must be one of {', '.join(c_code.REALS)}")
    spec = golden.scenario(control_period, u_max, anti_windup, rig)
    spec.check(get_plant(params.plant), options.dt, options.t1)
    c_code.check_real_range(params, control_period, u_max, real)
    m = spec.substeps(options.dt)
    if options.n_steps % m:
        raise InputError(
            "SimOptions.t1", options.t1, f"must be a whole number of control periods ({m} dt each)"
        )
    return options


def write_export(
    out_dir,
    params,
    control_period,
    *,
    u_max=None,
    anti_windup: bool = True,
    real: str = "double",
    prefix: str = "fxt",
    options: SimOptions | None = None,
    source: str = "a parameter set",
    version: str = "unknown",
    force: bool = False,
    fmu: bool = False,
    compiler: str | None = None,
    rig: Rig = Rig(),
) -> Export:
    """Export the controller of ``params`` at control period Tc into ``out_dir``.

    Args:
      out_dir: the folder (refused when it exists non-empty unless ``force``).
      params: the :class:`~fxt_jax.params.ParamSet`; its plant and x0 make the golden runs.
      control_period: Tc [s], a whole multiple of ``options.dt``.
      u_max, anti_windup: the actuator limit (None: none) and its anti-windup weight.
      real: the header's default ``FXT_REAL`` (``double`` or ``float``).
      prefix: the C symbol prefix (:func:`fxt_jax.export.c_code.check_prefix`).
      options: the golden runs' horizon and plant step (default 10 s, dt 1e-3, RK4).
      source, version: recorded in the header and the manifest.
      fmu: also write ``<prefix>.fmu`` (:mod:`fxt_jax.export.fmu`), with a binary for this
        platform built by ``compiler`` (:func:`fxt_jax.export.cc.find_compiler`'s rules)
        where one and FMPy's FMI headers are found, source-only otherwise.
      rig: the rig the controller is exported for (:class:`~fxt_jax.export.rig.Rig`): its
        delay is baked in (``FXT_DELAY``: the controller feeds its laws the command it sent
        that many periods earlier); its quantization and lag are the plant's, applied in the
        golden runs only.

    Raises:
      InputError: a bad value, named by field, before anything is written.
      CheckFailed: the compiler refused the FMU's wrapper (nothing is written).
    """
    options = validate(params, control_period, u_max, anti_windup, real, prefix, options, rig)
    names = file_names(prefix, fmu)
    header = c_code.header(
        params,
        control_period,
        u_max=u_max,
        anti_windup=anti_windup,
        real=real,
        prefix=prefix,
        source=source,
        version=version,
        delay=rig.delay,
    )
    runs, saturation = golden.golden_set(params, control_period, u_max, anti_windup, options, rig)
    baseline = params.controller in BASELINE_KINDS
    n, rules = (params.n, []) if baseline else (gains(params).n, list(gains(params).rules))
    manifest = {
        "tool": "fxt export",
        "version": version,
        "source": source,
        "prefix": prefix,
        "real": real,
        "n": n,
        "rules": rules,
        "controller": params.controller,
        "fuzzy_rules": None if baseline else params.rules,
        "control_period": float(control_period),
        "u_max": None if u_max is None else float(u_max),
        "anti_windup": bool(anti_windup and u_max is not None),
        # the rig the controller is exported for: its delay is the controller's (FXT_DELAY),
        # its quantization and lag the plant's (the golden runs)
        "rig": rig.as_dict(),
        # with a limit: whether a golden run reaches it (else the clip is never compared)
        "saturation": None if saturation is None else saturation.as_dict(),
        "golden_options": options.as_dict(),
        "tolerances": TOLERANCES,
        "state_columns": golden.state_columns(runs[0].state),
        "files": names,
        "runs": [
            {
                "label": r.label,
                "x0": r.x0.tolist(),
                "periods": len(r.t),
                "saturated_periods": int(r.saturated.sum()),
                "jax": r.summary,
            }
            for r in runs
        ],
        "params": to_dict(params),
    }
    text = {
        names["header"]: header,
        names["golden"]: golden.to_text(
            runs, [f"fxt export golden vectors: {source}", *golden_rig_lines(rig)]
        ),
        names["test"]: c_code.golden_test_source(prefix, params.controller),
        names["timing"]: c_code.time_source(prefix),
    }
    built = None
    with staged_output(out_dir, force=force) as tmp:
        if fmu:
            from fxt_jax.export.fmu import write_fmu

            built = write_fmu(
                os.path.join(tmp, names["fmu"]),
                header=header,
                params=params,
                control_period=control_period,
                u_max=u_max,
                anti_windup=anti_windup,
                prefix=prefix,
                source=source,
                version=version,
                stop_time=options.t1,
                compiler=compiler,
                delay=rig.delay,
            )
            manifest["fmu"] = {
                "fmi_version": "2.0",
                "kind": "co-simulation",
                "guid": built.guid,
                "platform": built.platform,
                "binary": built.note,
            }
        text[names["readme"]] = readme(manifest, params)
        for name, body in text.items():
            write_atomic(os.path.join(tmp, name), body)
        write_json(os.path.join(tmp, names["manifest"]), manifest)
    files = [*text, *([names["fmu"]] if fmu else []), names["manifest"]]
    return Export(os.fspath(out_dir), files, runs, manifest, saturation, built)


def golden_rig_lines(rig: Rig) -> list[str]:
    """The golden file's comment lines on the rig (none without one)."""
    lines = []
    d = rig.delay
    if d:
        lines.append(
            f"delay: {d} control period{'s' if d > 1 else ''}: u is the command sent at t (it acts "
            f"over [t + {d} Tc, t + {d + 1} Tc)), u_acting the one acting over [t, t + Tc)"
        )
    if rig.quantization is not None:
        lines.append(
            f"quantization: y = q round(x / q) with q = {list(rig.quantization)} (round half to "
            "even; 0: none); every run starts on that grid"
        )
    if rig.actuator_lag is not None:
        lines.append(
            f"actuator lag: tau = {rig.actuator_lag:g} s between the acting control and the plant"
        )
    return lines


def readme(manifest: dict, params) -> str:
    """``DIR/README.md`` of an export (and its FMU's section, with one)."""
    if manifest["controller"] in BASELINE_KINDS:
        text = baseline_readme(manifest, params, golden_table(manifest))
    else:
        text = paper_readme(manifest, params)
    return text + rig_section(manifest) + fmu_section(manifest)


def paper_readme(manifest: dict, params) -> str:
    """The README of an export of the paper's laws."""
    p, f, n = manifest["prefix"], manifest["files"], manifest["n"]
    up = p.upper()
    kind = "fixed-time (52)" if manifest["controller"] == "fixed-time" else "finite-time (Sec. 4)"
    limit = (
        f"|u| <= {manifest['u_max']:g} (anti-windup {'on' if manifest['anti_windup'] else 'off'})"
        if manifest["u_max"] is not None
        else "no actuator limit"
    )
    plant = get_plant(params.plant)
    units = UNITS.get(params.plant, "y and u in the units of the plant model")
    flags = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic"
    rows = golden_table(manifest)
    clip = f"clipped at +-{up}_U_MAX" if manifest["u_max"] is not None else "no limit"
    stack = (2 * n + sum(manifest["rules"]) + n * len(params.centers)) * 8
    dt = manifest["golden_options"]["dt"]
    rules = f"{manifest['fuzzy_rules']} ({' + '.join(map(str, manifest['rules']))} weights)"
    delay = manifest["rig"]["delay"]
    applied = "the acting u (below)" if delay else "the applied u"
    returns = (
        f"{step_returns(p, clip, delay)} and advances the state by one explicit Euler step of "
        f"Tc\nfrom y and {applied}"
    )
    return f"""# Exported controller: {manifest["source"]}

`fxt export` (fxt-jax {manifest["version"]}) wrote the seed paper's controller with this
parameter set as a header-only C99 file:

* {kind} law, order n = {n}, fuzzy rules {rules};
* control period Tc = {manifest["control_period"]:g} s, {limit};
* `{up}_REAL` is {manifest["real"]} by default.

{files_and_api(f, p, up, delay)} {returns}: the sampled-data law of docs/scenarios.md, the one
`fxt simulate --control-period` simulates.
`c.u_command` is the commanded control before the limit, `c.saturated` whether it exceeded
it. A non-finite return value means the controller diverged: stop the actuator.
Constants: `{up}_N`, `{up}_TC` [s], `{up}_LIMITED`, `{up}_U_MAX`, `{up}_ANTI_WINDUP`,
`{up}_FIXED_TIME`. `-D{up}_USE_FLOAT=1` (or `=0`) before the include picks float (double)
arithmetic (expf, logf, fabsf). Stack use of one step: about {stack} bytes in double.

## Units

Tc in seconds; the measurement y is the plant's full state x = (x_1..x_{n}) of
`{plant.name}` ({plant.description}); {units}.

## What is and is not included

Included: the fuzzy basis (12) as a log-space softmax, the backstepping recursion
(15)/(20)/(30)/(44)/(52) with the step gains kappa, the disturbance observers (22)-(51)
with their damping, the adaptive laws (21)/(54), the saturation and anti-windup weight, the
Euler update per period. Not included: the plant and its integration (the golden runs
integrate it with RK4 at dt = {dt:g} s); measurement filtering and noise (the golden runs
are noise-free and y is used as given); the timer that calls `{p}_step` every Tc (Tc is
baked in: another period is another controller); what to do when u is not finite.

## Check

```bash
cc {flags} -I. {f["test"]} -o test_{p} -lm && ./test_{p} {f["golden"]}
cc {flags} -D{up}_USE_FLOAT=1 -I. {f["test"]} -o test_{p}_f -lm && ./test_{p}_f {f["golden"]}
cc {flags} -I. {f["timing"]} -o time_{p} -lm && ./time_{p} {f["golden"]}
fxt export --check DIR    # the same, from the fxt command line (--real float for float)
```

The test passes when the largest difference, relative to the run's largest |value| of each
quantity, is within {TOLERANCES["double"]:g} in double and {TOLERANCES["float"]:g} in float.
Golden runs (JAX, float64, noise 0):

| run | x0 | periods | saturated | status | settling time [s] | peak \\|u\\| |
|---|---|---|---|---|---|---|
{rows}
"""


def golden_table(manifest: dict) -> str:
    """The rows of the README's table of golden runs, then whether they reach the limit."""
    rows = "\n".join(
        f"| {k} | {r['label']} = {r['x0']} | {r['periods']} | {r['saturated_periods']} | "
        f"{r['jax']['status']} | {r['jax']['settling_time']:.4g} | {r['jax']['peak_u']:.4g} |"
        for k, r in enumerate(manifest["runs"])
    )
    saturation = manifest.get("saturation")
    if saturation is None:
        return rows
    if saturation["exercised"]:
        return f"{rows}\n\nSaturation: {saturation['note']}."
    note = saturation["note"]
    return f"{rows}\n\n**Not checked: saturation.** {note[0].upper()}{note[1:]}."
