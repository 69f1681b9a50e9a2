"""Every built-in plant with its shipped set, in its documented box: the README's plant table.

    python benchmarks/plants.py [--n 400] [--json benchmarks/results/bench_plants.json]

Each row is ``fxt montecarlo --preset SET --box R --n 400`` (10 s at dt = 1e-3, seed 0):
settled, diverged, worst and median settling time, and, for tuned sets, the tuner's
training time from the set's provenance. Exits 1 if any row does not settle every state.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

from fxt_jax.params import presets
from fxt_jax.analysis.montecarlo import montecarlo  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling  # noqa: E402

# (preset, documented box R: every held-out state in [-R, R]^n settles)
ROWS = (
    ("tuned-case1", 3.0),
    ("chain3", 1.0),
    ("motor-arm", 3.0),
    ("duffing", 3.0),
    ("van-der-pol", 3.0),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--json", default="benchmarks/results/bench_plants.json")
    args = ap.parse_args(argv)
    rows, records = [], []
    for name, box in ROWS:
        p = presets.get(name)
        out = montecarlo(p, Sampling("box", box), count=args.n, options=SimOptions(t1=10.0))
        s = out.runs["fixed-time"].summary
        st = s["settling_time"] or {}
        prov = presets.provenance(name) or {}
        record = {
            "preset": name,
            "plant": p.plant,
            "order": p.n,
            "box": box,
            **s["counts"],
            "count": s["count"],
            "worst_settling_time": st.get("max"),
            "median_settling_time": st.get("median"),
            "tuning": " ".join([prov["start"], *(f"--set {o}" for o in prov.get("overrides", []))])
            if prov
            else "hand-set (docs/paper-notes.md)",
            "training_seconds": prov.get("training_seconds"),
        }
        records.append(record)
        fmt = lambda v: "-" if v is None else f"{v:.3g}"  # noqa: E731
        rows.append(
            [
                p.plant,
                p.n,
                f"[-{box:g},{box:g}]^{p.n}",
                f"{s['counts']['settled']}/{s['count']}",
                s["counts"]["diverged"],
                fmt(st.get("max")),
                fmt(st.get("median")),
                name,
                fmt(record["training_seconds"]),
            ]
        )
    print(
        table(
            rows,
            ["plant", "n", "box", "settled", "diverged", "worst s", "median s", "set", "train s"],
        )
    )
    write_json(args.json, {"n": args.n, "rows": records})
    failed = [r["preset"] for r in records if r["settled"] != r["count"]]
    if failed:
        print(f"not every state settled for: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
