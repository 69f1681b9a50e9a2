"""Theorem 1 and Lemma 4: the settling-time bound of a parameter set, and why it may not exist.

From (58)-(67): with alpha = 2 / (2 - b), eta = beta (2 - b),

    rho_{1,k} = delta_k - 1 - (p / 2) delta_k^2                      (58)
    rho_{2,k} = gamma_k (2 b_2 - 1) / (2 b_2) - l_k / (2 p)           (58), l_k fuzzy rules
    omega_1   = min{psi/2, c_1 psi / (2 n^(1-beta)), rho_{1,k}, rho_{2,k}}
    omega_2   = min{2^(beta-1), c_1^beta psi^beta / (2^beta n^(1-beta)),
                    rho_{1,k}^beta / n^(beta-1), rho_{2,k}^beta n^(beta-1)}
    omega_2_bar = n^(1-beta) omega_2                                   (67)
    T <= 1 / (omega_1 eta_0 (1 - alpha)) + 1 / (omega_2_bar eta_0 (beta - 1))   (Theorem 1)

for free analysis constants p > 0, b_1 > 1/2, b_2 > 1/2, 0 < eta_0 < 1. The bound holds only
if every rho is positive (and alpha < 1 < beta); otherwise there is no bound, and this
module says which condition fails and what gain would fix it.

Printing slips met on the way (implemented as noted):

1. c_1 is printed 2^(mu (b_1 - 0.5) / b_1). Completing the square in (56),
   mu psi chi~ chi^ <= -mu psi (2 b_1 - 1)/(2 b_1) chi~^2 + (b_1 mu psi / 2) chi*^2, so
   c_1 psi / 2 = mu psi (2 b_1 - 1) / (2 b_1), i.e. c_1 = 2 mu (b_1 - 0.5) / b_1 ("2 mu"
   printed as "2^mu"). Default ``c1_formula="derived"``; ``"printed"`` uses the print.
2. Theorem 1 defines omega_2_bar by omega_2's formula, (67) says omega_2_bar =
   n^(1-beta) omega_2, and (68) puts omega_2 in T. We use omega_2_bar = n^(1-beta) omega_2
   (the smaller, so T is the conservative one).
3. (64)-(66) write q_{1,k}, q_{2,k} for rho_{1,k}, rho_{2,k}; the alpha term of (65) has
   q_{2,k} where rho_{1,k} is meant. We use rho_{1,k} for Psi~ and rho_{2,k} for theta~.
4. Lemma 1 (2) has n^(1-s) where the number of terms p is meant; Y lists omega_S twice;
   Delta_x's second term has exponent 1/alpha on omega_2_bar but 1/beta on Y.
5. The residual set (68) depends on Y, which contains unknown constants (||theta_k||,
   chi*, the bounds Delta_chi, Delta_theta, Delta_Psi): it cannot be evaluated, and we
   report only the computable Gamma_1 of (27).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fxt_jax.model import fuzzy

C1_FORMULAS = ("derived", "printed")


@dataclasses.dataclass
class Condition:
    name: str
    holds: bool
    detail: str


@dataclasses.dataclass
class BoundReport:
    """Theorem 1 evaluated for one parameter set. ``T`` is None when no bound exists."""

    n: int
    alpha: float
    beta: float
    eta: float
    Gamma1: float
    rules: list
    eta0: float
    c1_formula: str
    conditions: list
    fixes: list
    T: float | None = None
    T_limit: float | None = None  # the bound's infimum, approached as eta_0 -> 1
    constants: dict = dataclasses.field(default_factory=dict)  # p, b1, b2, c1, rho1, rho2, omegas

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def c1_value(mu, b1, formula="derived"):
    """c_1 of (56): 2 mu (b_1 - 1/2) / b_1 (derived) or 2^(mu (b_1 - 1/2) / b_1) (printed)."""
    if formula == "derived":
        return 2.0 * mu * (b1 - 0.5) / b1
    if formula == "printed":
        return 2.0 ** (mu * (b1 - 0.5) / b1)
    raise ValueError(f"c1_formula = {formula!r}: choose one of {C1_FORMULAS}")


def gamma1_constant(b, ell):
    """Gamma_1 = (1 + b)/2 (2 ell / (1 - b))^(-(1 - b)/(1 + b)), eq. (27), computed in logs
    (inf, never an OverflowError, where it exceeds the float range: ell = 1e-300)."""
    b, ell = np.float64(b), np.float64(ell)
    with np.errstate(all="ignore"):
        return float((1 + b) / 2 * np.exp(-(1 - b) / (1 + b) * np.log(2 * ell / (1 - b))))


def omegas(n, beta, psi, c1, rho1, rho2):
    """(omega_1, omega_2, omega_2_bar) of Theorem 1 / (66)-(67) for arrays rho1, rho2.

    The powers are taken in logs, so huge or tiny gains (beta = 1e300, psi = 1e-300) give
    0 or inf where the true value leaves the float range, never an OverflowError or NaN;
    omega_2_bar = n^(1-beta) omega_2 is formed in logs too, so it stays finite where
    omega_2 alone would overflow.
    """
    n, beta, psi = np.float64(n), np.float64(beta), np.float64(psi)
    c1 = np.asarray(c1, np.float64)
    ln_n, zero = np.log(n), np.zeros_like(c1)
    with np.errstate(all="ignore"):
        ln_c1_psi = np.log(c1) + np.log(psi / 2)  # log(c1 psi / 2), never 0 * inf
        r1 = np.min(rho1, axis=-1) + zero
        r2 = np.min(rho2, axis=-1) + zero
        omega1 = np.minimum.reduce([zero + psi / 2, np.exp(ln_c1_psi + (beta - 1) * ln_n), r1, r2])
        log_omega2 = np.minimum.reduce(
            [
                zero + (beta - 1) * np.log(2.0),
                beta * ln_c1_psi + (beta - 1) * ln_n,
                beta * np.log(np.maximum(r1, 0)) - (beta - 1) * ln_n,
                beta * np.log(np.maximum(r2, 0)) + (beta - 1) * ln_n,
            ]
        )
        log_omega2 = np.where(np.isnan(log_omega2), -np.inf, log_omega2)
        return omega1, np.exp(log_omega2), np.exp((1 - beta) * ln_n + log_omega2)


def settling_bound(omega1, omega2_bar, alpha, beta, eta0):
    """T = 1 / (omega_1 eta_0 (1 - alpha)) + 1 / (omega_2_bar eta_0 (beta - 1)), Theorem 1
    (inf where a term leaves the float range)."""
    with np.errstate(all="ignore"):
        return 1.0 / (np.float64(omega1) * eta0 * (1 - alpha)) + 1.0 / (
            np.float64(omega2_bar) * eta0 * (np.float64(beta) - 1)
        )


@np.errstate(all="ignore")  # huge or tiny gains give inf or 0, then a condition says why
def theorem1(
    params, eta0: float = 0.5, c1_formula: str = "derived", b_max: float = 1e3, grid: int = 60
) -> BoundReport:
    """Evaluate Theorem 1 for ``params``, minimising T over p, b_1, b_2 in (1/2, b_max].

    T falls as b_1, b_2 grow (at the price of a larger residual set through Y), so the
    optimum sits at ``b_max``; ``eta0`` is fixed (T scales as 1/eta_0 and the residual set
    blows up as eta_0 -> 1); ``T_limit`` is the eta_0 -> 1 value.
    """
    if not 0 < eta0 < 1:
        raise ValueError(f"eta0 = {eta0!r}: must be in (0, 1)")
    n = params.n
    b, beta, psi, mu, ell = (
        float(np.asarray(getattr(params, k))) for k in ("b", "beta", "psi", "mu", "ell")
    )
    gamma, delta = np.asarray(params.gamma, float), np.asarray(params.delta, float)
    m = int(np.shape(params.centers)[0])
    rules = np.array([fuzzy.rule_count(i + 1, m, params.rules) for i in range(n)], float)
    alpha, eta = 2.0 / (2.0 - b), beta * (2.0 - b)
    conds, fixes = [], []

    conds.append(Condition("0 < alpha = 2/(2-b) < 1", 0 < alpha < 1, f"alpha = {alpha:.6g}"))
    conds.append(Condition("beta > 1", beta > 1, f"beta = {beta:.6g}"))
    # rho_{1,k} > 0  <=>  p < p_upper_k = 2 (delta_k - 1) / delta_k^2  (needs delta_k > 1)
    p_upper = 2.0 * (delta - 1.0) / delta**2
    # rho_{2,k} > 0 for some b_2 <= b_max  <=>  p > p_lower_k = l_k b_2 / (gamma_k (2 b_2 - 1))
    frac_b2 = (2 * b_max - 1) / (2 * b_max)
    p_lower = rules / (2.0 * gamma * frac_b2)
    for k in range(n):
        conds.append(
            Condition(
                f"delta_{k + 1} > 1 (rho_1,{k + 1} > 0 needs p < 2(delta-1)/delta^2)",
                bool(delta[k] > 1),
                f"delta_{k + 1} = {delta[k]:.6g}, so p < {max(p_upper[k], 0):.6g}",
            )
        )
        conds.append(
            Condition(
                f"rho_2,{k + 1} > 0 needs p > l_{k + 1} / (2 gamma_{k + 1}) (b_2 -> inf)",
                True,
                f"l_{k + 1} = {int(rules[k])} rules, gamma_{k + 1} = {gamma[k]:.6g}, so p > "
                f"{p_lower[k]:.6g}",
            )
        )
    lo, hi = float(np.max(p_lower)), float(np.min(p_upper))
    feasible = hi > lo and np.all(delta > 1)
    conds.append(
        Condition(
            "some p satisfies every rho_1,k > 0 and rho_2,k > 0",
            bool(feasible),
            f"needs {lo:.6g} < p < {hi:.6g}",
        )
    )
    report = BoundReport(
        n=n,
        alpha=alpha,
        beta=beta,
        eta=eta,
        Gamma1=gamma1_constant(b, ell),
        rules=[int(r) for r in rules],
        eta0=eta0,
        c1_formula=c1_formula,
        conditions=conds,
        fixes=fixes,
    )
    if not all(c.holds for c in conds):
        best_upper = 0.5  # max over delta of 2 (delta - 1) / delta^2, at delta = 2
        if np.any(delta <= 1):
            fixes.append(
                "raise every delta_k above 1 (delta_k = 2 maximises the admissible p range)"
            )
        if hi > 0:
            need = rules / (2.0 * hi * frac_b2)
            fixes.append(
                "raise gamma_k above l_k / (2 p_max) with p_max = min_k 2(delta_k-1)/delta_k^2 = "
                f"{hi:.6g}: gamma > [{', '.join(f'{g:.4g}' for g in need)}]"
            )
        if lo < best_upper:
            fixes.append("or move every delta_k towards 2, where p_max = 0.5 (then gamma_k > l_k)")
        fixes.append("or use fewer fuzzy rules l_k (the bound needs gamma_k > l_k / (2 p))")
        return report

    # p's lower end underflows to 0 for huge gamma_k (l_k / (2 gamma_k) < the smallest float):
    # any p > 0 satisfies rho_2,k > 0 then, so the grid starts a dozen decades below p's top
    lo = lo if lo > 0 else hi * 1e-12
    ps = np.geomspace(lo * (1 + 1e-9), hi * (1 - 1e-9), grid)
    bs = 0.5 + np.geomspace(1e-3, b_max - 0.5, grid)
    P, B1, B2 = np.meshgrid(ps, bs, bs, indexing="ij")
    rho1 = delta - 1.0 - P[..., None] / 2.0 * delta**2
    rho2 = gamma * (2 * B2[..., None] - 1) / (2 * B2[..., None]) - rules / (2 * P[..., None])
    c1 = c1_value(mu, B1, c1_formula)
    om1, om2, om2b = omegas(n, beta, psi, c1, rho1, rho2)
    with np.errstate(divide="ignore", invalid="ignore"):
        T = np.where((om1 > 0) & (om2b > 0), settling_bound(om1, om2b, alpha, beta, eta0), np.inf)
    i = np.unravel_index(np.argmin(T), T.shape)
    if not np.isfinite(T[i]):  # every rho > 0, so T is finite, but not as a float
        # the gain that sinks omega: beta far from 1..1e100, else the smaller of c_1 (mu), psi
        logs = {"mu": np.log(np.max(c1)), "psi": np.log(psi / 2)}
        key = "beta" if not 1 + 1e-12 < beta < 1e100 else min(logs, key=logs.get)
        value = {"mu": mu, "psi": psi, "beta": beta}[key]
        why = f" (c_1 <= {np.max(c1):.3g})" if key == "mu" else ""
        conds.append(
            Condition(
                "T within the float range",
                False,
                f"T exceeds {np.finfo(np.float64).max:.3g} s for these gains: {key} = "
                f"{value:.6g}{why} makes omega_1 or omega_2 underflow; no usable bound",
            )
        )
        fixes.append("move beta into 1 < beta <= 2" if key == "beta" else f"raise {key}")
        return report
    report.T = float(T[i])
    report.T_limit = float(T[i] * eta0)
    report.constants = {
        "p": float(P[i]),
        "b1": float(B1[i]),
        "b2": float(B2[i]),
        "c1": float(c1[i]),
        "rho1": [float(v) for v in rho1[i]],
        "rho2": [float(v) for v in rho2[i]],
        "omega1": float(om1[i]),
        "omega2": float(om2[i]),
        "omega2_bar": float(om2b[i]),
    }
    return report


def format_report(r: BoundReport) -> str:
    """Human-readable text of a :class:`BoundReport`."""
    lines = [
        f"Theorem 1 (fixed-time settling bound), n = {r.n}",
        f"  alpha = 2/(2-b) = {r.alpha:.6g}   beta = {r.beta:.6g}   eta = beta(2-b) = {r.eta:.6g}",
        f"  Gamma_1 (27) = {r.Gamma1:.6g}   fuzzy rules l_k = {r.rules}   c_1 formula: "
        f"{r.c1_formula}",
        "  conditions:",
    ]
    lines += [f"    [{'ok' if c.holds else 'FAILS'}] {c.name}: {c.detail}" for c in r.conditions]
    if r.T is None:
        lines.append(
            "  No settling-time bound: the conditions above fail, so Theorem 1 gives none."
        )
        lines += ["  what would fix it:"] + [f"    - {f}" for f in r.fixes]
    else:
        c = r.constants
        lines += [
            f"  best constants: p = {c['p']:.6g}, b_1 = {c['b1']:.6g}, b_2 = {c['b2']:.6g}, c_1 = "
            f"{c['c1']:.6g}",
            f"  rho_1,k = {[round(v, 6) for v in c['rho1']]}   rho_2,k = "
            f"{[round(v, 6) for v in c['rho2']]}",
            f"  omega_1 = {c['omega1']:.6g}   omega_2 = {c['omega2']:.6g}   omega_2_bar = "
            f"{c['omega2_bar']:.6g}",
            f"  T <= {r.T:.6g} s at eta_0 = {r.eta0:g} (tends to {r.T_limit:.6g} s as eta_0 -> 1,",
            "       while the residual set, which depends on unknown constants through Y, grows "
            "without bound)",
        ]
    return "\n".join(lines)


def bound_summary(params) -> dict | None:
    """{T, failing} of :func:`theorem1` for a set of the fixed-time law; None for any other
    controller (the finite-time law, a baseline), which the theorem says nothing about."""
    if params.controller != "fixed-time":
        return None
    bound = theorem1(params)
    return {"T": bound.T, "failing": [c.name for c in bound.conditions if not c.holds]}
