"""Embedded Runge-Kutta pairs with a PI step-size controller, on one flat state vector.

The pieces of an error-controlled step, as pure functions that vmap over lanes: the
tableaus (Bogacki-Shampine 3(2), Tsitouras 5(4), Dormand-Prince 5(4); all first-same-as-last,
so an accepted step's last stage is the next step's first), one attempted step with its error
estimate, the scaled RMS error norm, the PI controller's step factor, the initial step guess,
the pairs' own fourth-order dense output (Dormand-Prince: Shampine's continuous extension, as
scipy's RK45 has it; Tsitouras: his interpolant, as diffrax has it) and the cubic Hermite
interpolant between an accepted step's ends (the band metrics, and BS3's dense output).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Tableau(NamedTuple):
    """An explicit FSAL pair: stages ``c``, rows ``a`` (stage j from stages < j; the last row
    is the solution weights), ``e`` = b - b_hat (the error weights, one per stage) and
    ``order`` the lower order of the pair (the error estimate's); ``dense``, one row per
    stage, the coefficients of theta^1..theta^4 of its weight in the continuous extension
    z(t + theta h) = z + h sum_i b_i(theta) k_i (None: the cubic Hermite interpolant)."""

    c: tuple
    a: tuple
    e: tuple
    order: int
    dense: tuple | None = None


BS3 = Tableau(
    c=(0.0, 1 / 2, 3 / 4, 1.0),
    a=((1 / 2,), (0.0, 3 / 4), (2 / 9, 1 / 3, 4 / 9)),
    e=(2 / 9 - 7 / 24, 1 / 3 - 1 / 4, 4 / 9 - 1 / 3, -1 / 8),
    order=2,
)

TSIT5 = Tableau(
    c=(0.0, 0.161, 0.327, 0.9, 0.9800255409045097, 1.0, 1.0),
    a=(
        (0.161,),
        (-0.008480655492356989, 0.335480655492357),
        (2.897153057105493, -6.359448489975075, 4.3622954328695815),
        (5.325864828439257, -11.748883564062828, 7.4955393428898365, -0.09249506636175525),
        (
            5.86145544294642,
            -12.92096931784711,
            8.159367898576159,
            -0.071584973281401,
            -0.028269050394068383,
        ),
        (
            0.09646076681806523,
            0.01,
            0.4798896504144996,
            1.379008574103742,
            -3.290069515436081,
            2.324710524099774,
        ),
    ),
    e=(
        -0.00178001105222577714,
        -0.0008164344596567469,
        0.007880878010261995,
        -0.1447110071732629,
        0.5823571654525552,
        -0.45808210592918697,
        1 / 66,
    ),
    order=4,
    # Tsitouras (2011), b_i(theta) expanded in powers of theta (diffrax's _Tsit5Interpolation)
    dense=(
        (1.0, -2.763706197274826, 2.9132554618219126, -1.0530884977290216),
        (0.0, 0.13169999999999998, -0.2234, 0.1017),
        (0.0, 3.930296236894751, -5.941033872131505, 2.490627285651253),
        (0.0, -12.411077166933676, 30.338188630282318, -16.548102889244902),
        (0.0, 37.50931341651104, -88.1789048947664, 47.37952196281928),
        (0.0, -27.896526289197286, 65.09189467479368, -34.87065786149661),
        (0.0, 1.5, -4.0, 2.5),
    ),
)

_DP5_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0)
_DP5_BHAT = (5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40)
DP5 = Tableau(
    c=(0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0),
    a=(
        (1 / 5,),
        (3 / 40, 9 / 40),
        (44 / 45, -56 / 15, 32 / 9),
        (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
        (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
        _DP5_B[:6],
    ),
    e=tuple(b - bh for b, bh in zip(_DP5_B, _DP5_BHAT)),
    order=4,
    # Shampine's continuous extension (Hairer, Norsett & Wanner II.6; scipy's RK45.P)
    dense=(
        (1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
        (0.0, 0.0, 0.0, 0.0),
        (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
        (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
        (
            0.0,
            127303824393 / 49829197408,
            -318862633887 / 49829197408,
            701980252875 / 199316789632,
        ),
        (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
        (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423),
    ),
)

PAIRS = {"tsit5": TSIT5, "bs3": BS3, "dopri5": DP5}


def attempt(tableau: Tableau, f, t, z, k1, h):
    """One attempted step of ``tableau`` from (t, z) with f(t, z) = ``k1`` known (FSAL).

    Returns (z_new, err, k_last, aux_last): the solution, the local error estimate (a vector
    like z), f at (t + h, z_new) and what f reported there (the controller's signals)."""
    return attempt_staged(tableau, f, t, z, k1, h)[:4]


def attempt_staged(tableau: Tableau, f, t, z, k1, h):
    """:func:`attempt`, also returning the stages (a list of vectors like z) for the dense
    output (:func:`dense_coefficients`)."""
    ks = [k1]
    aux = None
    for c, row in zip(tableau.c[1:], tableau.a):
        zi = z + h * sum(w * k for w, k in zip(row, ks) if w != 0.0)
        k, aux = f(t + c * h, zi)
        ks.append(k)
    z_new = zi  # FSAL: the last stage is evaluated at the solution
    err = h * sum(w * k for w, k in zip(tableau.e, ks) if w != 0.0)
    return z_new, err, ks[-1], aux, ks


def dense_coefficients(tableau: Tableau, ks, h):
    """q, shape (4, len(z)): the step's continuous extension z(t + theta h) = z +
    sum_p q_p theta^(p + 1) from its stages ``ks`` (``tableau.dense`` must be set)."""
    rows = tableau.dense
    return jnp.stack([h * sum(r[p] * k for r, k in zip(rows, ks) if r[p] != 0.0) for p in range(4)])


def dense(z0, q, s):
    """The continuous extension of a step from ``z0`` with coefficients ``q`` at fraction
    ``s`` in [0, 1]."""
    return z0 + s * (q[0] + s * (q[1] + s * (q[2] + s * q[3])))


def attempt_looped(tableau: Tableau, f, t, z, k1, h):
    """:func:`attempt` with the stages in a ``fori_loop``: one copy of f in the compiled
    program instead of one per stage (compiles several times faster; same numbers up to the
    order of the sums)."""
    s = len(tableau.c)
    a = jnp.zeros((s, s), z.dtype)
    for i, row in enumerate(tableau.a):
        a = a.at[i + 1, : len(row)].set(jnp.asarray(row, z.dtype))
    c = jnp.asarray(tableau.c, z.dtype)
    ks = jnp.zeros((s,) + z.shape, z.dtype).at[0].set(k1)
    _, aux0 = jax.eval_shape(f, t, z)

    def stage(i, state):
        ks, zi, _ = state
        zi = z + h * (a[i] @ ks)
        k, aux = f(t + c[i] * h, zi)
        return ks.at[i].set(k), zi, aux

    aux0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), aux0)
    ks, z_new, aux = jax.lax.fori_loop(1, s, stage, (ks, z, aux0))
    err = h * (jnp.asarray(tableau.e, z.dtype) @ ks)
    return z_new, err, ks[-1], aux


def error_norm(err, z, z_new, rtol, atol):
    """RMS of err / (atol + rtol max(|z|, |z_new|)); inf when anything is not finite."""
    scale = atol + rtol * jnp.maximum(jnp.abs(z), jnp.abs(z_new))
    r = jnp.sqrt(jnp.mean(jnp.square(err / scale)))
    ok = jnp.isfinite(r) & jnp.all(jnp.isfinite(z_new))
    return jnp.where(ok, r, jnp.inf)


class Controller(NamedTuple):
    """PI step-size control (Hairer & Wanner's, Soderlind's coefficients 0.7 / k and 0.4 / k
    with k the error estimate's order + 1): factors clipped to [fmin, fmax], safety 0.9."""

    safety: float = 0.9
    fmin: float = 0.2
    fmax: float = 10.0
    alpha: float = 0.7
    beta: float = 0.4


def step_factor(ctrl: Controller, order: int, err, err_prev):
    """The factor h_next / h: the PI law when the step is accepted (err <= 1), an integral
    shrink (never below fmin) when it is rejected."""
    k = order + 1.0
    safe = jnp.where(jnp.isfinite(err) & (err > 0), err, jnp.where(err > 0, 1e300, 1e-10))
    pi = ctrl.safety * safe ** (-ctrl.alpha / k) * err_prev ** (ctrl.beta / k)
    shrink = ctrl.safety * safe ** (-1.0 / k)
    factor = jnp.where(err <= 1.0, pi, shrink)
    return jnp.clip(factor, ctrl.fmin, ctrl.fmax)


def initial_step(z0, k0, rtol, atol, h_max):
    """The first step: Hairer, Norsett & Wanner's first estimate (II.4) 0.01 ||z0|| / ||f0||
    in the scaled norm, without their second evaluation of f (the controller corrects a poor
    guess within a few attempts; one copy of f fewer to compile)."""
    scale = atol + rtol * jnp.abs(z0)
    d0 = jnp.sqrt(jnp.mean(jnp.square(z0 / scale)))
    d1 = jnp.sqrt(jnp.mean(jnp.square(k0 / scale)))
    h0 = jnp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / jnp.maximum(d1, 1e-300))
    return jnp.where(jnp.isfinite(h0) & (h0 > 0), jnp.minimum(h0, h_max), 1e-6 * h_max)


def hermite_basis(s):
    """The cubic Hermite basis (h00, h10, h01, h11) at fraction ``s`` in [0, 1], for the
    values z0, h f0, z1, h f1 (plain arithmetic: numpy in, numpy out)."""
    s2, s3 = s * s, s * s * s
    return 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2


def hermite(z0, z1, f0, f1, h, s):
    """The cubic Hermite interpolant of a step at fraction ``s`` in [0, 1] (broadcasts over a
    leading axis of ``s`` when the endpoint values have one more axis on the right)."""
    h00, h10, h01, h11 = hermite_basis(s)
    return h00 * z0 + h10 * h * f0 + h01 * z1 + h11 * h * f1


def hermite_max(z0, z1, f0, f1, h, s_lo):
    """max over s in [s_lo, 1] of |the Hermite interpolant|, per component, exactly: the
    cubic's values at both ends and at the roots of its derivative that fall between."""
    a = 2 * z0 + h * f0 - 2 * z1 + h * f1
    b = -3 * z0 - 2 * h * f0 + 3 * z1 - h * f1
    c = h * f0
    disc = b * b - 3 * a * c
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    quadratic = jnp.abs(a) > 1e-12 * (jnp.abs(b) + jnp.abs(c) + 1e-300)
    safe_a = jnp.where(quadratic, a, 1.0)
    safe_b = jnp.where(b != 0, b, 1.0)
    cands = [
        jnp.where(quadratic, (-b + root) / (3 * safe_a), -c / (2 * safe_b)),
        jnp.where(quadratic, (-b - root) / (3 * safe_a), -c / (2 * safe_b)),
    ]
    best = jnp.maximum(
        jnp.abs(hermite(z0, z1, f0, f1, h, s_lo)), jnp.abs(hermite(z0, z1, f0, f1, h, 1.0))
    )
    for s in cands:
        s = jnp.clip(jnp.where(jnp.isfinite(s), s, 1.0), s_lo, 1.0)
        best = jnp.maximum(best, jnp.abs(hermite(z0, z1, f0, f1, h, s)))
    return best
