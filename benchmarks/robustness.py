"""Nominal-tuned against robust-tuned under each scenario knob, at growing strength.

    python benchmarks/robustness.py [--n 200] [--json benchmarks/results/bench_robustness.json]

For each knob of robust-arm (docs/scenarios.md) alone, and for all of them together, the
knob's range is scaled by a strength s in (0, 1] (s = 1 is robust-arm's range, s = 0 the
nominal plant) and each set is run from the same initial states in [-3, 3]^2 with one draw
per state (``fxt_jax.analysis.montecarlo``, 10 s at dt = 1e-3). Prints a table of settled fraction
and worst settling time, writes JSON and docs/robustness.png.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

from fxt_jax.io.files import save_figure  # noqa: E402
from matplotlib.figure import Figure

from fxt_jax.params import presets
from fxt_jax.analysis.montecarlo import montecarlo  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling  # noqa: E402
from fxt_jax.sim.scenario import ScenarioSpec  # noqa: E402

SETS = {
    "nominal-tuned (tuned-case1)": "tuned-case1",
    "robust-tuned (tuned-robust-arm)": "tuned-robust-arm",
}
STRENGTHS = (0.25, 0.5, 0.75, 1.0)


def knobs_at(knob: str, s: float) -> dict:
    """The knobs of one family at strength s (robust-arm's range at s = 1)."""
    spread = 0.3 * s
    constants = {k: {"scale": [1 - spread, 1 + spread]} for k in ("m", "L", "M")}
    families = {
        "plant constants m, L, M": constants,
        "disturbance amplitude": {"disturbance_scale": {"uniform": [0.0, 3.0 * s]}},
        "disturbance frequency d2_omega": {"d2_omega": {"log_uniform": [0.01, 0.01 * 200.0**s]}},
        "actuator limit u_max": {"u_max": 20.0 / s},
        "sampling 10 ms + noise": {"control_period": 0.01, "noise": 1e-3 * s},
    }
    if knob == "all (robust-arm)":
        merged = {}
        for v in families.values():
            merged |= v
        return merged
    return families[knob]


KNOBS = (
    "plant constants m, L, M",
    "disturbance amplitude",
    "disturbance frequency d2_omega",
    "actuator limit u_max",
    "sampling 10 ms + noise",
    "all (robust-arm)",
)


def settled(out) -> tuple:
    s = out.runs[out.controllers[0]].summary
    worst = s["settling_time"]["max"] if s["settling_time"] else None
    return s["fraction_settled"], s["counts"]["diverged"], worst


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--n", type=int, default=200, help="initial states per point (default 200)")
    ap.add_argument("--json", default="benchmarks/results/bench_robustness.json")
    ap.add_argument("--figure", default="docs/robustness.png")
    args = ap.parse_args()
    options = SimOptions(t1=10.0, dt=1e-3)
    results = {label: {} for label in SETS}
    rows = []
    for label, preset in SETS.items():
        p = presets.get(preset)
        base = settled(montecarlo(p, Sampling("box", 3.0), count=args.n, seed=1, options=options))
        for knob in KNOBS:
            curve = [(0.0, *base)]
            for s in STRENGTHS:
                spec = ScenarioSpec(f"{knob} x{s:g}", knobs_at(knob, s))
                out = montecarlo(
                    p, Sampling("box", 3.0), count=args.n, seed=1, options=options, scenario=spec
                )
                curve.append((s, *settled(out)))
                frac, div, worst = curve[-1][1:]
                rows.append(
                    [
                        label.split(" ")[0],
                        knob,
                        f"{s:g}",
                        f"{frac:.3f}",
                        div,
                        "-" if worst is None else f"{worst:.2f}",
                    ]
                )
                print(" | ".join(map(str, rows[-1])), flush=True)
            results[label][knob] = [
                {"strength": c[0], "fraction_settled": c[1], "diverged": c[2], "worst": c[3]}
                for c in curve
            ]
    print(table(rows, ["set", "knob", "strength", "settled", "diverged", "worst settled [s]"]))
    write_json(args.json, {"n": args.n, "t1": options.t1, "dt": options.dt, "results": results})
    fig = Figure(figsize=(15, 6))
    axes = fig.subplots(2, 3).ravel()
    for ax, knob in zip(axes, KNOBS):
        for label in SETS:
            curve = results[label][knob]
            ax.plot(
                [c["strength"] for c in curve],
                [c["fraction_settled"] for c in curve],
                "o-",
                label=label,
            )
        ax.set_title(knob, fontsize=10)
        ax.set_xlabel("strength (1 = robust-arm's range)")
        ax.set_ylabel("fraction settled within 10 s")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"settled fraction against knob strength, {args.n} states in [-3, 3]^2, one draw each"
    )
    fig.tight_layout()
    save_figure(fig, args.figure)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
