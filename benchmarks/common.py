"""Shared set-up and helpers for the benchmark scripts: machine description, tables, JSON.

Importing this module prepares a benchmark process the way the command line prepares its own:
the repository root and tests/ (for the independent ``reference`` implementation) on the
path, this package's XLA flags (``fxt_jax.io.hostconfig``; set any device count or affinity
before importing), and float64 enabled. JAX's backend is not started here.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(_HERE, ".."), os.path.join(_HERE, "..", "tests")]

from fxt_jax.io import hostconfig

hostconfig.configure()
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

# the README's headline tuned set, shipped as the preset tuned-case1 (with its provenance)
TUNED_PRESET = os.path.join(_HERE, "..", "fxt_jax", "params", "data", "tuned-case1.json")


def machine() -> dict:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
    }


def timed(f):
    """(f(), wall seconds it took)."""
    t = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t


def write_json(path: str, payload: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump({"machine": machine(), **payload}, fh, indent=2)
    print(f"wrote {path}")


def table(rows: list, headers: list) -> str:
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(headers)]
    line = lambda cells: "  ".join(str(c).rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(headers), line(["-" * w for w in widths])] + [line(r) for r in rows])


def print_fastest(records: list, target: float, width: int = 26) -> dict:
    """Print and return the fastest record of each method whose error is within ``target``
    (records: dicts with method, setting, error, ms), for the work-precision tables."""
    best = {}
    for r in records:
        if r["error"] <= target and r["ms"] < best.get(r["method"], {"ms": float("inf")})["ms"]:
            best[r["method"]] = r
    print(f"\nfastest at error <= {target:g}:")
    for m, r in best.items():
        print(f"  {m:{width}s} {r['ms']:.2f} ms ({r['setting']}, error {r['error']:.2e})")
    return best
