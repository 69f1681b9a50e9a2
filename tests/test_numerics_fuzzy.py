"""sig^a and the fuzzy basis: exact values, finite gradients at the singular points."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.test_util import check_grads

from fxt_jax.model import fuzzy
from fxt_jax.model.numerics import sig


# XLA on CPU flushes subnormal inputs to zero, so they are left out of the comparison
@given(x=st.floats(-1e3, 1e3).filter(lambda v: v == 0 or abs(v) > 1e-300), a=st.floats(0.05, 5.0))
@settings(max_examples=200, deadline=None)
def test_sig_value_matches_definition(x, a):
    expected = np.sign(x) * abs(x) ** a
    assert float(sig(jnp.float64(x), jnp.float64(a))) == pytest.approx(
        expected, rel=1e-12, abs=1e-300
    )


@pytest.mark.parametrize("a,expected", [(0.2, 0.0), (0.5, 0.0), (1.0, 1.0), (1.4, 0.0), (2.5, 0.0)])
def test_sig_gradient_at_zero_is_finite_and_documented(a, expected):
    gx = jax.grad(sig, argnums=0)(0.0, a)
    ga = jax.grad(sig, argnums=1)(0.0, a)
    assert float(gx) == expected and float(ga) == 0.0


def test_sig_gradient_away_from_zero_matches_analytic():
    x, a = -0.7, 0.6
    assert float(jax.grad(sig)(x, a)) == pytest.approx(a * abs(x) ** (a - 1))
    assert float(jax.grad(sig, argnums=1)(x, a)) == pytest.approx(
        np.sign(x) * abs(x) ** a * np.log(abs(x))
    )
    check_grads(jax.jit(lambda z: sig(z, 0.6)), (x,), order=2, modes=("fwd", "rev"))


CENTERS = jnp.array([-2.0, -1.0, 0.0, 1.0, 2.0])


@pytest.mark.parametrize("rules", ["shared", "grid"])
def test_basis_equals_printed_ratio_of_products(rules):
    x = jnp.array([0.3, -1.2])
    got = fuzzy.basis(x, CENTERS, 1.0, rules)
    mu = np.exp(-((np.asarray(x)[:, None] - np.asarray(CENTERS)[None, :]) ** 2) / 2)
    combos = (
        [[k, k] for k in range(5)]
        if rules == "shared"
        else list(itertools.product(range(5), repeat=2))
    )
    firing = np.array([mu[0, a] * mu[1, b] for a, b in combos])
    np.testing.assert_allclose(got, firing / firing.sum(), rtol=1e-12)
    assert got.shape == (fuzzy.rule_count(2, 5, rules),)


def test_basis_finite_far_from_centres_and_sums_to_one():
    basis = jax.jit(lambda x: fuzzy.basis(x, CENTERS, 1.0, "shared"))  # op by op: 1.6 s
    for x in ([1e3], [-1e4, 5e3], [0.0, 0.0]):
        phi = basis(jnp.array(x))
        assert np.all(np.isfinite(phi)) and float(jnp.sum(phi)) == pytest.approx(1.0)
        assert float(jnp.dot(phi, phi)) <= 1.0  # the property phi^T phi <= 1 used in (26)
    g = jax.jit(jax.grad(lambda x: fuzzy.output(jnp.arange(5.0), x, CENTERS, 1.0, "shared")))(
        jnp.array([1e3, -2e3])
    )
    assert np.all(np.isfinite(g))


def test_unknown_rule_layout_is_an_error():
    with pytest.raises(ValueError, match="rules must be one of"):
        fuzzy.rule_count(2, 5, "diagonal")
