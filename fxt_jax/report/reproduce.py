"""Section 4 reproduced: both cases, observer as printed and damped, and the finite-time
comparison; figures in the layout of the paper's Figures 2-11 and a REPORT.md.
"""

from __future__ import annotations

import os

from fxt_jax.io.files import save_figure, write_atomic, write_json
from fxt_jax.params import presets
from fxt_jax.params.paramset import with_damped_observer
from fxt_jax.sim.engine import simulate
from fxt_jax.sim.metrics import Status, summary_to_dict
from fxt_jax.sim.options import SimOptions

PAPER_CLAIMS = {
    "settles_within": 4.0,  # "converge to near-zero within 4 s" (both cases, Figs. 2-3, 6-7)
    "precision_fixed_time": (5.8e-3, 1.5e-3),  # |x_1|, |x_2| at 20 s, case 1 (Figs. 10-11)
    "precision_finite_time": (8e-3, 3.2e-3),
}

VARIANTS = {
    "fixed-time, observer as printed": lambda p: p,
    "fixed-time, damped observer": with_damped_observer,
    "finite-time (Section 4)": lambda p: p.replace(controller="finite-time"),
}

FIGURES = [  # (file, case, signal key, state index, y label, paper's caption)
    ("fig02_case1_x1.png", 1, "x", 0, "$x_1$", "Figure 2: x_1, case 1"),
    ("fig03_case1_x2.png", 1, "x", 1, "$x_2$", "Figure 3: x_2, case 1"),
    ("fig04_case1_chi_hat.png", 1, "chi_hat", None, r"$\hat\chi$", "Figure 4: chi_hat, case 1"),
    ("fig05_case1_u.png", 1, "u", None, "u", "Figure 5: control, case 1"),
    ("fig06_case2_x1.png", 2, "x", 0, "$x_1$", "Figure 6: x_1, case 2"),
    ("fig07_case2_x2.png", 2, "x", 1, "$x_2$", "Figure 7: x_2, case 2"),
    ("fig08_case2_chi_hat.png", 2, "chi_hat", None, r"$\hat\chi$", "Figure 8: chi_hat, case 2"),
    (
        "fig09_case2_u.png",
        2,
        "u",
        None,
        "u",
        "Figure 9: control, case 2 (printed caption says x_2)",
    ),
]


def run_all(t1: float = 20.0, dt: float = 1e-3, progress=print):
    """Simulate every case x variant; returns {(case, variant): Trajectory}."""
    SimOptions(t1=t1, dt=dt)  # refuse a bad horizon before the first simulation
    out = {}
    for case in (1, 2):
        base = presets.get(f"paper-case{case}")
        for variant, make in VARIANTS.items():
            # the fixed step the report states (RK4 at dt), as the paper's figures
            traj = simulate(make(base), t1=t1, dt=dt, integrator="rk4")
            out[(case, variant)] = traj
            s = summary_to_dict(traj.summary)
            if progress:
                progress(
                    f"case {case}, {variant}: {s['status']}, settling {s['settling_time']:.3f} s, "
                    f"|x(t1)| = [{s['final_abs'][0]:.2e}, {s['final_abs'][1]:.2e}]"
                )
    return out


def _row(case, variant, traj, t1):
    s = summary_to_dict(traj.summary)
    settle = (
        f"{s['settling_time']:.2f}"
        if s["status"] == Status.SETTLED.label
        else f"> {t1:g} ({s['status']})"
    )
    return (
        f"| {case} | {variant} | {settle} | {s['final_abs'][0]:.2e} | {s['final_abs'][1]:.2e} | "
        f"{s['tail_max'][0]:.2e} | {s['tail_max'][1]:.2e} | {s['effort']:.3g} | {s['peak_u']:.3g} |"
    )


def verdicts(results, t1):
    """Plain statements of what matches the paper's claims and what does not."""
    lines = []
    claim_t = PAPER_CLAIMS["settles_within"]
    fx, ft = PAPER_CLAIMS["precision_fixed_time"], PAPER_CLAIMS["precision_finite_time"]
    for case in (1, 2):
        for variant in (v for v in VARIANTS if v.startswith("fixed")):
            s = summary_to_dict(results[(case, variant)].summary)
            ok_t = s["status"] == Status.SETTLED.label and s["settling_time"] <= claim_t
            ok_p = s["final_abs"][0] <= fx[0] and s["final_abs"][1] <= fx[1]
            lines.append(
                f"- Case {case}, {variant}: settles within {claim_t:g} s: "
                f"**{'yes' if ok_t else 'no'}** "
                f"({s['settling_time']:.2f} s, {s['status']}); precision at {t1:g} s at least the "
                "paper's "
                f"({fx[0]:g}, {fx[1]:g}): **{'yes' if ok_p else 'no'}** "
                f"({s['final_abs'][0]:.2e}, {s['final_abs'][1]:.2e})."
            )
    s = summary_to_dict(results[(1, "finite-time (Section 4)")].summary)
    lines.append(
        f"- Case 1, finite-time: precision at {t1:g} s ({s['final_abs'][0]:.2e}, "
        f"{s['final_abs'][1]:.2e}) "
        f"against the paper's ({ft[0]:g}, {ft[1]:g}); settles in {s['settling_time']:.2f} s "
        f"({s['status']})."
    )
    return lines


def report_markdown(results, t1, dt) -> str:
    header = [
        "# Section 4 reproduced",
        "",
        f"Horizon {t1:g} s, RK4 at dt = {dt:g}, float64; settling band max_i |x_i| <= 0.02. "
        "'Observer as printed' is k_i = 0; 'damped' is k_i = 2 sqrt(delta_i).",
        "",
        "## Paper's claims",
        "",
        f"- Both cases converge to near zero within {PAPER_CLAIMS['settles_within']:g} s (Figs. "
        "2-3, 6-7).",
        "- Precision at 20 s, case 1: fixed-time 5.8e-3 (x_1), 1.5e-3 (x_2); finite-time 8e-3, "
        "3.2e-3 "
        "(Figs. 10-11).",
        "",
        "## Measured",
        "",
        "| case | controller | settling time [s] | abs x1(t1) | abs x2(t1) | max abs x1, last 10% "
        "| "
        "max abs x2, last 10% | effort (int u^2) | peak abs u |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [
        _row(case, variant, results[(case, variant)], t1) for case in (1, 2) for variant in VARIANTS
    ]
    explain = [
        "",
        "## What matches, what does not, and why",
        "",
        *verdicts(results, t1),
        "",
        "- The observer as printed, (22)/(32)/(51), makes e = x_i - phi_i obey e'' + delta_i e = "
        "Psi_i': "
        "an undamped oscillator at sqrt(delta_i) = 1.41 rad/s. Its estimate Psi_hat never settles, "
        "and the oscillation is fed into the control, so the states ring around the band for most "
        "of "
        "the horizon. The damping k_i (x_i - phi_i) (a documented deviation, off by default) "
        "removes that.",
        "- The paper's text contradicts itself on which controller converges within 4 s and 10 s "
        "(Section 4, after Figure 11); its figures' claim is that the fixed-time controller is "
        "faster "
        "and more precise, which is what the damped observer shows.",
        "- Parameters the paper does not give are ours (documented in `fxt_jax.params.schema` and "
        "docs/paper-notes.md): gamma_1 = 1, "
        "theta_hat(0) = 0, phi(0) = x(0), five Gaussian memberships with centres -2..2 and width "
        "1 and "
        "rule j = j-th membership of every input. Different choices change the transients.",
        "",
        "## Figures",
        "",
        "Figures 2-9 of the paper, each with the printed and the damped observer; Figures 10-11 "
        "compare "
        "the finite-time controller with the fixed-time one (damped observer) in case 1.",
        "",
    ]
    figs = [f"![{f[5]}]({f[0]})" for f in FIGURES] + [
        "![Figure 10: x_1, finite- vs fixed-time](fig10_case1_x1_finite_vs_fixed.png)",
        "![Figure 11: x_2, finite- vs fixed-time](fig11_case1_x2_finite_vs_fixed.png)",
    ]
    return "\n".join(header + rows + explain + figs) + "\n"


def write_figures(results, out_dir) -> list:
    """Figures 2-11 of the paper into ``out_dir``; returns the file names."""
    from fxt_jax.report import figures  # matplotlib only when figures are drawn

    written = []
    for fname, case, key, index, ylabel, caption in FIGURES:
        trajs = {v: results[(case, v)] for v in VARIANTS if not v.startswith("finite")}
        fig = figures.comparison_figure(
            trajs, key, index, ylabel=ylabel, title=caption, inset=(15, 20)
        )
        save_figure(fig, os.path.join(out_dir, fname))
        written.append(fname)
    for fname, index, ylabel, num in (
        ("fig10_case1_x1_finite_vs_fixed.png", 0, "$x_1$", 10),
        ("fig11_case1_x2_finite_vs_fixed.png", 1, "$x_2$", 11),
    ):
        trajs = {
            v: results[(1, v)]
            for v in (
                "finite-time (Section 4)",
                "fixed-time, damped observer",
                "fixed-time, observer as printed",
            )
        }
        fig = figures.comparison_figure(
            trajs,
            "x",
            index,
            ylabel=ylabel,
            inset=(15, 20),
            title=f"Figure {num}: {ylabel.strip('$')}, case 1, finite- vs fixed-time",
        )
        save_figure(fig, os.path.join(out_dir, fname))
        written.append(fname)
    return written


def metrics_table(results) -> dict:
    return {
        f"case{case}/{variant}": summary_to_dict(traj.summary)
        for (case, variant), traj in results.items()
    }


def reproduce(out_dir=None, t1: float = 20.0, dt: float = 1e-3, progress=print) -> dict:
    """Run Section 4; if ``out_dir`` is given, write figures, metrics.json and REPORT.md there.

    Returns:
      {"case1/<variant>": metrics dict, ...}.
    """
    results = run_all(t1, dt, progress)
    table = metrics_table(results)
    if out_dir is not None:
        write_json(
            os.path.join(out_dir, "metrics.json"),
            {"t1": t1, "dt": dt, "paper_claims": PAPER_CLAIMS, "results": table},
        )
        write_atomic(os.path.join(out_dir, "REPORT.md"), report_markdown(results, t1, dt))
        write_figures(results, out_dir)
    return table
