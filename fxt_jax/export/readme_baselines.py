"""``DIR/README.md`` of an exported baseline controller (PID, ADRC, super-twisting): which
controller, its equations as exported, its gains, the API and how to check it
(:func:`fxt_jax.export.writer.readme` calls :func:`baseline_readme`)."""

from __future__ import annotations

from fxt_jax.plants.registry import get_plant

UNITS = {
    "one-link-arm": "y = (q [rad], q' [rad/s]), the joint angle and rate; u = F [N m], the "
    "joint torque",
}
#: the largest relative difference a check accepts, per arithmetic
TOLERANCES = {"double": 1e-9, "float": 1e-4}

EQUATIONS = {
    "pid": """PID on the measured state, anti-windup by {aw}; state z (the integral of y_1),
z = 0 at `{p}_init`:

    u_c = -(ki z + k_1 y_1 + ... + k_n y_n)        (k_1 = kp, k_2 = kd, k_3 = kd2, ...)
    u_a = clip(u_c, -U, U)
    z  <- z + Tc z',  z' = y_1                     (no anti-windup)
          z' = 0 if saturated and y_1 u_c < 0, else y_1     (anti-windup, kb = 0)
          z' = y_1 - (kb / ki) (u_a - u_c)                  (anti-windup, kb > 0)""",
    "adrc": """Linear ADRC: an extended state observer zhat of order n + 1 on y_1 (observer gains
l_i = C(n+1, i) w_o^i, all observer poles at -w_o; controller gains
k_i = C(n, i-1) w_c^(n-i+1), all controller poles at -w_c); zhat = (y0_1, ..., y0_n, 0) at
`{p}_init`:

    u_c  = (-(k_1 zhat_1 + ... + k_n zhat_n) - zhat_(n+1)) / b0
    u_a  = clip(u_c, -U, U)
    zhat <- Ad zhat + Bd (u_o, y_1)     (u_o = u_a with anti-windup, u_c without)

Ad, Bd are the exact zero-order-hold discretisation of the observer zhat' = M zhat +
G (u_o, y_1) over one period, [[Ad, Bd], [0, I]] = exp([[M, G], [0, 0]] Tc), computed once
at export time in float64 by the library's matrix exponential and baked into the header.""",
    "sta": """Super-twisting sliding mode on s = y_n + c_1 y_1 + ... + c_(n-1) y_(n-1), without an
equivalent control; state v, v = 0 at `{p}_init`:

    u_c = -k1 |s|^(1/2) sign(s) + v
    u_a = clip(u_c, -U, U)
    v  <- v + Tc v',  v' = -k2 sign(s)             (no anti-windup)
          v' = 0 if saturated and v' u_c > 0, else -k2 sign(s)   (anti-windup)

sign(0) = 0 and |s|^(1/2) sign(s) = 0 at s = 0.""",
}
STATE = {"pid": "`c.z`", "adrc": "`c.zhat[0..n]`", "sta": "`c.v` (and the last s, `c.s`)"}
NAME = {"pid": "PID", "adrc": "linear ADRC", "sta": "super-twisting"}


def files_and_api(f: dict, p: str, up: str, delay: int = 0) -> str:
    """The files table and the API section every export's README shares (``f``: the file
    names, ``p``/``up``: the symbol prefix in lower and upper case; ``delay``: the
    export's)."""
    when = (
        "hold u until the next call."
        if not delay
        else f"send u at once: the rig applies it {_periods(delay)} later (below)."
    )
    return f"""| file | what |
|---|---|
| `{f["header"]}` | the controller: no allocation, no I/O, no globals, only `<math.h>` |
| `{f["golden"]}` | golden vectors of the JAX sampled-data loop: per period y, u, the state |
| `{f["test"]}` | drives the header with the golden measurements and compares |
| `{f["timing"]}` | ns per step (min / median / max over 10^5 steps), fraction of Tc |
| `export.json` | what was exported, how, and the JAX runs' metrics |{fmu_row(f)}

## API

```c
#include "{f["header"]}"
{p}_controller c;                                  /* the controller's state */
void {p}_init({p}_controller *c, const {up}_REAL y0[{up}_N]);  /* from the first measurement */
{up}_REAL {p}_step({p}_controller *c, const {up}_REAL y[{up}_N]);  /* once per period */
```

Call `{p}_init` with the first measurement y0, then every Tc: `u = {p}_step(&c, y)` with
the measurement y taken at the start of the period (the first call takes y0 again), and
{when}"""


def _periods(d: int) -> str:
    return "one period" if d == 1 else f"{d} periods"


def step_returns(p: str, clip: str, delay: int) -> str:
    """What `<prefix>_step` returns, in the README's words."""
    if not delay:
        return f"`{p}_step` returns the control for the period starting now\n({clip})"
    return (
        f"`{p}_step` returns the command to send now ({clip}), which acts over the period\n"
        f"starting {_periods(delay)} later,"
    )


def timing_diagram(d: int, p: str) -> str:
    """Which u is sent and which acts at each tick, for a delay of ``d`` periods."""
    ticks = list(range(d + 3)) if d <= 2 else [0, 1, None, d, d + 1]
    cells = [
        ("tick (every Tc)", lambda k: f"t{k}"),
        ("sample", lambda k: f"y{k}"),
        (f"u = {p}_step(&c, y)", lambda k: f"u{k}"),
        ("acting: c.u_acting", lambda k: "0" if k < d else f"u{k - d}"),
    ]
    width = max(len(name) for name, _ in cells) + 2
    rows = [
        name.ljust(width) + "".join(("..." if k is None else cell(k)).ljust(9) for k in ticks)
        for name, cell in cells
    ]
    rows[2] += "  send each one at once"
    rows[3] += "  the plant's input (0 until the first command arrives)"
    return "\n".join(row.rstrip() for row in rows)


def rig_section(manifest: dict) -> str:
    """The README's section on the rig the controller was exported for (empty without one):
    which u acts when under its delay, and what its quantization and lag are (the plant's)."""
    rig = manifest.get("rig") or {}
    d, q, tau = rig.get("delay", 0), rig.get("quantization"), rig.get("actuator_lag")
    if not (d or q or tau):
        return ""
    p = manifest["prefix"]
    parts = ["\n## The rig\n"]
    if d:
        s_ = "s" if d > 1 else ""
        parts.append(
            f"Exported for a rig that applies a command {_periods(d)} after it is sent (a "
            f"delay of\nd = {d}: computation, a bus, the drive's cycle; `{p.upper()}_DELAY`). "
            f"`{p}_step` returns the\ncommand to **send now**; the rig makes it act over the "
            f"period starting {_periods(d)} later.\nThe controller's own laws (observers, "
            "adaptive laws, integrators, anti-windup) are fed the\ncommand acting in each "
            f"period: the one it returned {d} call{s_} earlier, clipped, `c.u_acting`\n(0 until "
            "the first command arrives). `c.u_command` and `c.saturated` are of the command\n"
            f"computed now.\n\n```text\n{timing_diagram(d, p)}\n```\n\n"
            "* On the rig it was exported for: send the return value at once, every tick; the "
            "rig's\n  own latency delays it. Delaying it again yourself would make the delay 2d.\n"
            "* On a rig without that latency: export again without `--delay`, or apply\n"
            "  `c.u_acting` instead of the return value (the controller then adds the delay "
            "itself).\n"
        )
    if q or tau:
        plant = []
        if q:
            plant.append(
                f"the encoder's quantization q = {q} (y_i = q_i round(x_i / q_i), round half to "
                "even; 0: none)"
            )
        if tau:
            plant.append(f"the actuator's lag tau = {tau:g} s (after the limit)")
        both = bool(q and tau)
        them = "them" if both else "it"
        grid = (
            ", and start on the encoder's grid (x0 rounded to it), so the first measurement is "
            "the state itself"
            if q
            else ""
        )
        parts.append(
            f"\n{'; '.join(plant)[0].upper()}{'; '.join(plant)[1:]} {'are' if both else 'is'} the "
            f"rig's own, in the plant's world: the\ncontroller does nothing about {them} (y is "
            f"used as given). The golden runs apply {them}\nto the plant{grid}.\n"
        )
    return "".join(parts)


def fmu_row(f: dict) -> str:
    """The files table's row of the FMU (none without one)."""
    if "fmu" not in f:
        return ""
    return f"\n| `{f['fmu']}` | the controller as an FMI 2.0 Co-Simulation FMU (below) |"


def fmu_section(manifest: dict) -> str:
    """The README's section on the FMU (empty without one)."""
    if "fmu" not in manifest.get("files", {}):
        return ""
    f, n, tc = manifest["files"]["fmu"], manifest["n"], manifest["control_period"]
    return f"""
## FMU

`{f}` is this controller as an FMI 2.0 Co-Simulation FMU ({manifest["fmu"]["binary"]};
`sources/` holds the header and the one wrapper, which any importer can build). Per
communication point t_k = k Tc: set the inputs `y[1]` .. `y[{n}]` (the measured state),
read `u` (the control for [t_k, t_k + Tc): y feeds u directly), `u_command` and
`saturated`, then `doStep(t_k, Tc)` advances the controller by one period; the y of
initialisation start it as `{manifest["prefix"]}_init` does. The communication step must be
Tc = {tc:g} s (any other is refused with fmi2Error and a log message). `Tc`, the limit and
the gains are fixed parameters (baked in: another value is refused), `state.*` the
controller's state.
`fxt export --check DIR` validates it with FMPy, replays the golden vectors through it and
closes it with the plant (docs/fmu.md).
"""


def baseline_readme(manifest: dict, params, golden_rows: str) -> str:
    """The README of a baseline export (``golden_rows``: the golden runs' table rows)."""

    kind, p, f, n = manifest["controller"], manifest["prefix"], manifest["files"], manifest["n"]
    up = p.upper()
    limited = manifest["u_max"] is not None
    limit = (
        f"|u| <= {manifest['u_max']:g} (anti-windup {'on' if manifest['anti_windup'] else 'off'})"
        if limited
        else "no actuator limit"
    )
    gains = ", ".join(f"{k} = {float(v):g}" for k, v in params.gains.items())
    aw = "back-calculation" if kind == "pid" and float(params.gains["kb"]) > 0 else None
    equations = EQUATIONS[kind].format(p=p, aw=aw or "conditional integration")
    update = "the exact zero-order hold" if kind == "adrc" else "one explicit Euler step of Tc"
    plant = get_plant(params.plant)
    units = UNITS.get(params.plant, "y and u in the units of the plant model")
    flags = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic"
    clip = f"clipped at +-{up}_U_MAX" if limited else "no limit"
    dt = manifest["golden_options"]["dt"]
    delay = (manifest.get("rig") or {}).get("delay", 0)
    returns = f"{step_returns(p, clip, delay)} and advances the state ({STATE[kind]}) by {update}"
    return f"""# Exported controller: {manifest["source"]}

`fxt export` (fxt-jax {manifest["version"]}) wrote the baseline controller `{kind}`
({NAME[kind]}, docs/baselines.md) with this parameter set as a header-only C99 file:

* controller `{kind}`, order n = {n}, gains {gains};
* control period Tc = {manifest["control_period"]:g} s, {limit};
* `{up}_REAL` is {manifest["real"]} by default.

## Equations (the sampled-data law, per control period)

y is the state measured at the start of the period, u_c the commanded control, u_a the
applied one (u_a = u_c without a limit); "saturated" means |u_c| > U, and anti-windup acts
only with a limit that is not switched off.

{equations}

{files_and_api(f, p, up, delay)} {returns}: the sampled-data law of
docs/baselines.md, the one `fxt simulate --control-period` simulates.
`c.u_command` is the commanded control before the limit, `c.saturated` whether it exceeded
it. A non-finite return value means the controller diverged: stop the actuator.
Constants: `{up}_N`, `{up}_TC` [s], `{up}_LIMITED`, `{up}_U_MAX`, `{up}_ANTI_WINDUP`,
`{up}_CONTROLLER` (`"{kind}"`). `-D{up}_USE_FLOAT=1` (or `=0`) before the include picks
float (double) arithmetic.

## Units

Tc in seconds; the measurement y is the plant's full state x = (x_1..x_{n}) of
`{plant.name}` ({plant.description}); {units}.

## What is and is not included

Included: the control law, the saturation and the anti-windup, the state's update per
period. Not included: the plant and its integration (the golden runs integrate it with RK4
at dt = {dt:g} s); measurement filtering and noise (the golden runs are noise-free and y is
used as given); the timer that calls `{p}_step` every Tc (Tc is baked in: another period is
another controller); what to do when u is not finite.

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
{golden_rows}
"""
