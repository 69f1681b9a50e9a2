"""Theorem 1: conditions, fixes, and the bound's arithmetic."""

import numpy as np
import pytest

from fxt_jax.model.theory import (
    c1_value,
    format_report,
    gamma1_constant,
    omegas,
    settling_bound,
    theorem1,
)
from fxt_jax.params import presets


def test_paper_gains_admit_no_bound_and_the_fix_is_named():
    r = theorem1(presets.get("paper-case1"))
    assert r.T is None
    failing = [c for c in r.conditions if not c.holds]
    assert failing and "some p" in failing[0].name
    assert any("gamma" in f and "5.00" in f for f in r.fixes)
    text = format_report(r)
    assert "No settling-time bound" in text and "FAILS" in text


def test_bound_exists_after_the_suggested_fix_and_matches_formula():
    p = presets.get("paper-case1").replace(gamma=np.array([6.0, 6.0]))
    r = theorem1(p, eta0=0.5)
    assert r.T is not None and np.isfinite(r.T) and r.T_limit == pytest.approx(r.T * 0.5)
    c = r.constants
    n, beta, b = 2, 1.1, -2 / 7
    alpha = 2 / (2 - b)
    rho1 = 2 - 1 - c["p"] / 2 * 4
    rho2 = 6 * (2 * c["b2"] - 1) / (2 * c["b2"]) - 5 / (2 * c["p"])
    np.testing.assert_allclose(c["rho1"], [rho1, rho1])
    np.testing.assert_allclose(c["rho2"], [rho2, rho2])
    c1 = 2 * 16 * (c["b1"] - 0.5) / c["b1"]
    omega1 = min(1 / 32, c1 / 16 / (2 * n ** (1 - beta)), rho1, rho2)
    omega2 = min(
        2 ** (beta - 1),
        c1**beta * (1 / 16) ** beta / (2**beta * n ** (1 - beta)),
        rho1**beta / n ** (beta - 1),
        rho2**beta * n ** (beta - 1),
    )
    assert c["omega1"] == pytest.approx(omega1) and c["omega2"] == pytest.approx(omega2)
    T = 1 / (omega1 * 0.5 * (1 - alpha)) + 1 / (n ** (1 - beta) * omega2 * 0.5 * (beta - 1))
    assert r.T == pytest.approx(T)


def test_bound_is_minimised_over_free_constants():
    p = presets.get("paper-case1").replace(gamma=np.array([6.0, 6.0]))
    r = theorem1(p)
    alpha, beta, n = r.alpha, r.beta, 2
    rng = np.random.default_rng(0)
    for _ in range(200):  # no admissible random choice beats the reported minimum by more than 1%
        pp = rng.uniform(0.42, 0.5)
        b1, b2 = 0.5 + rng.uniform(1e-3, 1e3, 2)
        rho1 = np.array([1 - pp * 2] * 2)
        rho2 = np.array([6 * (2 * b2 - 1) / (2 * b2) - 5 / (2 * pp)] * 2)
        if rho2.min() <= 0:
            continue
        o1, _, o2b = omegas(n, beta, 1 / 16, np.array([c1_value(16, b1)]), rho1[None], rho2[None])
        assert settling_bound(float(o1[0]), float(o2b[0]), alpha, beta, 0.5) >= r.T * 0.99


def test_printed_c1_differs_and_is_selectable():
    assert c1_value(16, 1.0, "derived") == pytest.approx(16.0)
    assert c1_value(16, 1.0, "printed") == pytest.approx(2**8)
    with pytest.raises(ValueError):
        c1_value(16, 1.0, "other")
    assert gamma1_constant(-2 / 7, 0.5) > 0


def test_delta_at_most_one_fails_rho1():
    p = presets.get("paper-case1").replace(delta=np.array([0.9, 2.0]), gamma=np.array([50.0, 50.0]))
    r = theorem1(p)
    assert r.T is None and any(not c.holds and "delta_1" in c.name for c in r.conditions)
    assert any("delta_k above 1" in f for f in r.fixes)


def test_cli_bound_with_printed_c1(capsys):
    import json

    from fxt_jax.cli import main

    argv = ["bound", "--preset", "paper-case1", "--set", "gamma=6,6", "--json"]
    assert main(argv) == 0
    derived = json.loads(capsys.readouterr().out)
    assert main(argv + ["--c1", "printed"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["c1_formula"] == "printed" and derived["c1_formula"] == "derived"
    # the flag reaches the arithmetic: each report's c_1 is its formula at its own b_1
    for report, formula in ((printed, "printed"), (derived, "derived")):
        c = report["constants"]
        assert c["c1"] == pytest.approx(c1_value(16, c["b1"], formula), rel=1e-12)
    assert printed["constants"]["c1"] != pytest.approx(derived["constants"]["c1"], rel=1e-3)
    # c_1 = 2^(mu (b1 - 1/2) / b1) is far larger than 2 mu (b1 - 1/2) / b1, so omega_1 is not
    # limited by the chi term and the bound cannot be larger
    assert printed["T"] <= derived["T"] + 1e-9
