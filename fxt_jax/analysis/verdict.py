"""Statistics over a Monte-Carlo run and the verdict on the fixed-time claim.

The paper's claim (Theorem 1, Remark 3) is that the settling time does not depend on the
initial state. :func:`verdict` bins the samples by ||x0|| and says, in plain words, whether
the worst settling time is bounded and flat, growing, or whether the loop is not stable
beyond a radius (some sample diverged) or not settled within the horizon (none diverged, but
some were still outside the band at t1). Statistics are over the settled samples only, with
counts beside them.
"""

from __future__ import annotations

import numpy as np

from fxt_jax.analysis.initial_states import norms as row_norms
from fxt_jax.analysis.statistics import distribution, settled_statistics
from fxt_jax.errors import whole_number
from fxt_jax.sim.diagnostics import component_names
from fxt_jax.sim.metrics import Status


def statistics(results, controller: str = "fixed-time") -> dict:
    """Counts by status and the distributions over the settled samples of a batch
    ``Summary``: what ``summary.json`` reports per controller."""
    status = np.asarray(results.status)
    settled = status == Status.SETTLED
    stats = settled_statistics(results)
    names = component_names(results.final_abs.shape[1], controller)
    diverged = status == Status.DIVERGED
    runaway = np.asarray(results.runaway)[diverged]
    return {
        "count": stats.count,
        "counts": {s.label: int(np.sum(status == s)) for s in Status},
        "fraction_settled": stats.fraction_settled,
        "settling_time": distribution(results.settling_time[settled]),
        "effort": distribution(results.effort[settled]),
        "peak_u": distribution(results.peak_u[settled]),
        "first_divergence_time": distribution(results.t_fail[diverged]),
        "runaway": {names[k]: int(np.sum(runaway == k)) for k in np.unique(runaway)},
    }


def norm_bins(x0s, results, n_bins: int = 8) -> list:
    """Settling time against ||x0||: equal-width bins from the smallest to the largest norm."""
    norms = row_norms(x0s)
    edges = (
        np.linspace(norms.min(), norms.max(), n_bins + 1) if norms.size else np.zeros(n_bins + 1)
    )
    which = np.clip(np.searchsorted(edges, norms, side="right") - 1, 0, n_bins - 1)
    status = np.asarray(results.status)
    out = []
    for b in range(n_bins):
        sel = which == b
        settled = sel & (status == Status.SETTLED)
        st = results.settling_time[settled]
        out.append(
            {
                "lo": float(edges[b]),
                "hi": float(edges[b + 1]),
                "count": int(sel.sum()),
                "settled": int(settled.sum()),
                "not_settled": int((sel & (status == Status.NOT_SETTLED)).sum()),
                "diverged": int((sel & (status == Status.DIVERGED)).sum()),
                "max_settling_time": float(st.max()) if st.size else None,
                "median_settling_time": float(np.median(st)) if st.size else None,
            }
        )
    return out


def verdict(x0s, results, n_bins: int = 8, flat_tolerance: float = 1.25) -> dict:
    """Bounded and flat, growing, not stable beyond a radius (a sample diverged), or not
    settled within the horizon (nothing diverged); in plain words.

    growth = worst settling time in the largest-norm bin with settled samples over that in
    the smallest-norm one. ``flat`` means growth <= ``flat_tolerance`` and every sample
    settled. The failure radius is the smallest ||x0|| of a sample that did not settle.
    """
    whole_number("n_bins", n_bins, 1)
    bins = norm_bins(x0s, results, n_bins)
    # bins whose worst sample needed time to settle (a bin of states starting inside the band
    # has settling time 0, and a ratio against 0 says nothing)
    with_settled = [b for b in bins if b["max_settling_time"]]
    growth = (
        with_settled[-1]["max_settling_time"] / max(with_settled[0]["max_settling_time"], 1e-12)
        if len(with_settled) >= 2
        else None
    )
    norms = row_norms(x0s)
    failed = np.asarray(results.status) != Status.SETTLED
    radius = float(norms[failed].min()) if failed.any() else None
    # every sample with a smaller norm settled: the failure radius, or the largest norm tried;
    # None when no sample settled inside the failure radius (a radius nothing supports)
    all_settled_radius = radius if failed.any() else float(norms.max())
    if failed.any() and not np.any(norms < radius):
        all_settled_radius = None
    n_div = int(np.sum(np.asarray(results.status) == Status.DIVERGED))
    if failed.any() and n_div == 0:  # nothing ran away: the horizon was too short to tell
        kind = "not settled within the horizon"
        text = (
            f"not settled within the horizon beyond ||x0|| = {radius:.3g}: {int(failed.sum())} "
            f"of {failed.size} samples were still outside the band at t1 and none diverged "
            "(a longer horizon may settle them)"
        )
    elif failed.any():
        kind = "not stable beyond a radius"
        text = (
            f"not stable beyond ||x0|| = {radius:.3g}: {int(failed.sum())} of {failed.size} "
            f"samples did not settle ({n_div} diverged)"
        )
    elif growth is not None and growth <= flat_tolerance:
        kind, text = (
            "bounded and flat",
            f"bounded and flat: worst settling time grows x{growth:.2f} from the smallest to the "
            "largest ||x0|| bin",
        )
    elif growth is not None:
        kind, text = (
            "growing",
            f"growing: worst settling time grows x{growth:.2f} from the smallest to the largest "
            "||x0|| bin",
        )
    else:
        kind, text = "undetermined", "too few settled samples to compare bins"
    if failed.any() and growth is not None:
        text += (
            f"; among settled samples the worst settling time grows x{growth:.2f} "
            "across ||x0|| bins"
        )
    return {
        "kind": kind,
        "text": text,
        "growth": growth,
        "failure_radius": radius,
        "all_settled_radius": all_settled_radius,
        "bins": bins,
    }
