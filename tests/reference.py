"""An independent numpy/scipy implementation of the paper's closed loop, for the tests.

Written from the paper's equations, not from fxt_jax: it reads a parameter set in its JSON
form (a plain dict), uses a flat state vector and scalar loops, and integrates with
scipy's ``solve_ivp`` at tight tolerances. Nothing here imports fxt_jax.

Readings of the paper it shares with the library (docs/paper-notes.md), so an agreement
does not test these: x_{n+1} := u in the last observer (51); |v|^eta sig^(tau-2)(v) as one
power; the finite-time comparison law with the Psi_hat and 2^(3 beta - 2) terms dropped
from u and, by the same pattern, from the virtual controls; the observer damping k_i (a
deviation, 0 = the paper); the step gains kappa_i on the feedback terms (a deviation, 1 = the
paper); the open choices (Gaussian memberships, shared or grid rules,
theta_hat(0) = 0, phi(0) = x(0)). Everything else (the recursion (15)/(20)/(30)/(44)/(52),
the adaptive laws, the plants) is written here independently.

State layout: [x (n), theta_hat_1 (l_1), ..., theta_hat_n (l_n), Psi_hat (n), phi (n),
chi_hat, effort].
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.integrate import solve_ivp


def sig(v, a):
    return np.sign(v) * np.abs(v) ** a


def plant_terms(name, c, t, x):
    """(f(x) + d(t, x), input gain) of eq. (1) for the built-in plants, from their equations."""
    if name == "one-link-arm":
        # N q'' + M q' + m g L sin q = F, x1 = q, x2 = q'; d1 = 0.1 cos x1 sin x2, d2 = sin(0.01 t)
        f = [
            0.1 * np.cos(x[0]) * np.sin(x[1]),
            -(c["M"] * x[1] + c["m"] * c["g"] * c["L"] * np.sin(x[0])) / c["N"] + np.sin(0.01 * t),
        ]
        return np.array(f), 1.0 / c["N"]
    if name == "third-order-chain":
        a, k, e = c["a"], c["k"], c["e"]
        f = [
            a * np.sin(x[0]) + e * np.sin(x[0]) * np.sin(t),
            -a * x[1] + a * np.sin(x[0]) * np.cos(x[1]) + e * x[1] * np.cos(x[0]) * np.sin(0.5 * t),
            -x[2] - k * np.sin(x[0]) + np.sin(0.01 * t),
        ]
        return np.array(f), 1.0
    if name == "motor-arm":
        # physical variables: q = x1, q' = x2, armature current I = D x3, voltage V = u
        q, dq, current = x[0], x[1], c["D"] * x[2]
        torque_disturbance = c["tl_amp"] * dq * np.cos(t)
        ddq = (current - c["B"] * dq - c["N"] * np.sin(q) + torque_disturbance) / c["D"]
        voltage_disturbance = c["v_amp"] * np.sin(c["v_omega"] * t)
        # La I' = V + v_d - R I - Km q'  and  x3' = I' / D: split into f + d and the u part
        dcurrent_free = (voltage_disturbance - c["R"] * current - c["Km"] * dq) / c["La"]
        f = [0.0, ddq - x[2], dcurrent_free / c["D"]]
        return np.array(f), 1.0 / (c["La"] * c["D"])
    if name == "duffing":
        # x'' + c x' + a x + b x^3 = u + F cos(omega t)
        xx, v = x
        f = [0.0, -c["c"] * v - c["a"] * xx - c["b"] * xx**3 + c["F"] * np.cos(c["omega"] * t)]
        return np.array(f), 1.0
    if name == "van-der-pol":
        # x'' - mu (1 - x^2) x' + x = u + F sin(omega t)
        xx, v = x
        f = [0.0, c["mu"] * (1 - xx**2) * v - xx + c["F"] * np.sin(c["omega"] * t)]
        return np.array(f), 1.0
    raise KeyError(name)


def fuzzy_basis(xbar, centers, width, rules):
    """Eq. (12) with Gaussian memberships exp(-(x - c)^2 / (2 w^2)).

    The ratio of products is evaluated with every exponent shifted by the largest one (the
    same ratio), so that it stays defined when all memberships underflow far from the centres.
    """
    expo = [[-((xj - ck) ** 2) / (2 * width**2) for ck in centers] for xj in xbar]
    if rules == "shared":
        combos = [[k] * len(xbar) for k in range(len(centers))]
    else:
        combos = list(itertools.product(range(len(centers)), repeat=len(xbar)))
    total = np.array([sum(expo[j][combo[j]] for j in range(len(xbar))) for combo in combos])
    firing = np.exp(total - total.max())
    return firing / firing.sum()


class Loop:
    """The closed loop of a JSON-style parameter dict ``P``."""

    def __init__(self, P, constants):
        self.P = P
        self.c = constants
        self.n = len(P["x0"])
        m = len(P["fuzzy"]["centers"])
        self.l = [m if P["fuzzy"]["rules"] == "shared" else m ** (i + 1) for i in range(self.n)]

    def unpack(self, z):
        n = self.n
        x = z[:n]
        thetas, k = [], n
        for li in self.l:
            thetas.append(z[k : k + li])
            k += li
        psi_hat, phi = z[k : k + n], z[k + n : k + 2 * n]
        return x, thetas, psi_hat, phi, z[k + 2 * n]

    def initial(self):
        P = self.P
        parts = [np.array(P["x0"], float)] + [np.zeros(li) for li in self.l]
        parts += [np.array(P.get("psi_hat0", [0.0] * self.n), float), np.array(P["x0"], float)]
        return np.concatenate(parts + [np.array([P["chi_hat0"], 0.0])])

    def control(self, z):
        """Backstepping recursion: returns u, varthetas, bases, theta^T phi (eqs. 15, 20, 52)."""
        P, n = self.P, self.n
        x, thetas, psi_hat, _, chi = self.unpack(z)
        b, beta, ell, psi = P["b"], P["beta"], P["ell"], P["psi"]
        eta = beta * (2 - b)
        fixed = P["controller"] == "fixed-time"
        sigma = 0.0
        varthetas, bases, tphis = [], [], []
        for i in range(n):
            tau_i, tau_next = 1 + i * b, 1 + (i + 1) * b
            v = sig(x[i], 1 / tau_i) - sig(sigma, 1 / tau_i)
            phi_i = fuzzy_basis(
                x[: i + 1], P["fuzzy"]["centers"], P["fuzzy"]["width"], P["fuzzy"]["rules"]
            )
            tphi = float(thetas[i] @ phi_i)
            one = 1.0 if i < n - 1 else 0.0
            kappa = P.get("kappa", [1.0] * n)[i]
            feedback = sig(v, tau_next) * (ell * chi + one + psi) + 0.25 * sig(v, 2 - tau_next)
            compensate = tphi
            if fixed:
                # |v|^eta * sig^(tau-2)(v), written as the paper prints it (v != 0 here)
                term = abs(v) ** eta * sig(v, tau_next - 2) if v != 0 else 0.0
                feedback += 2 ** (3 * beta - 2) * term
                compensate += psi_hat[i]
            new = -kappa * feedback - compensate
            varthetas.append(v)
            bases.append(phi_i)
            tphis.append(tphi)
            sigma = new
        return sigma, np.array(varthetas), bases, np.array(tphis)

    def rhs(self, t, z):
        P, n = self.P, self.n
        x, thetas, psi_hat, phi, chi = self.unpack(z)
        u, v, bases, tphi = self.control(z)
        fd, g = plant_terms(P["plant"], self.c, t, x)
        xnext = np.append(x[1:], u)
        dx = fd + xnext
        dx[-1] = fd[-1] + g * u
        dtheta = [
            sig(v[i], 2 - (1 + (i + 1) * P["b"])) * bases[i] - P["gamma"][i] * thetas[i]
            for i in range(n)
        ]
        e = x - phi
        dpsi = np.array(P["delta"]) * e
        dphi = xnext + tphi + psi_hat + np.array(P["observer_damping"]) * e
        dchi = P["ell"] * np.sum(v**2) - P["mu"] * P["psi"] * chi
        return np.concatenate([dx, *dtheta, dpsi, dphi, [dchi, u**2]])


def simulate(P, constants, t1, dt, rtol=1e-11, atol=1e-12, method="DOP853", blowup=1e6):
    """Solve the loop with solve_ivp; returns t, x (N+1, n), chi_hat, psi_hat, phi, effort, u.

    Integration stops (``diverged_at``) when a state component other than the effort
    integral leaves [-blowup, blowup].
    """
    loop = Loop(P, constants)
    n_steps = int(round(t1 / dt))
    t_eval = np.arange(n_steps + 1) * dt

    def escape(t, z):
        return blowup - np.max(np.abs(z[:-1]))

    escape.terminal = True
    sol = solve_ivp(
        loop.rhs,
        (0.0, t_eval[-1]),
        loop.initial(),
        method=method,
        t_eval=t_eval,
        rtol=rtol,
        atol=atol,
        events=escape,
    )
    assert sol.status in (0, 1), sol.message
    z = sol.y.T
    n = loop.n
    k = n + sum(loop.l)
    u = np.array([loop.control(zi)[0] for zi in z])
    return {
        "t": sol.t,
        "x": z[:, :n],
        "psi_hat": z[:, k : k + n],
        "phi": z[:, k + n : k + 2 * n],
        "chi_hat": z[:, k + 2 * n],
        "effort": z[:, k + 2 * n + 1],
        "u": u,
        "diverged_at": float(sol.t_events[0][0]) if sol.status == 1 else None,
    }


def settling(ref, t1, eps=0.02):
    """(status, settling time) from a reference solution, with the library's definitions."""
    if ref["diverged_at"] is not None:
        return "diverged", t1
    outside = np.nonzero(np.max(np.abs(ref["x"]), axis=1) > eps)[0]
    if outside.size == 0:
        return "settled", 0.0
    if outside[-1] == len(ref["t"]) - 1:
        return "not_settled", t1
    return "settled", float(ref["t"][outside[-1] + 1])
