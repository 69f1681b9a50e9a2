"""The JAX closed loop against the independent numpy/scipy implementation in reference.py.

The JAX loop runs RK4 at dt = 5e-4 and is compared on the reference's 1e-3 grid. At the
default dt = 1e-3 the largest difference seen is 1.7e-5 (case 2, finite-time): the
fractional powers (down to sig^0.2 in case 2) make the vector field non-Lipschitz where an
error variable crosses 0, which costs fixed-step RK4 its fourth order there; halving dt
gives 3.5e-6. So 1e-5 is checked at 5e-4, and dt = 1e-3 at 2.5e-5.
"""

import jax
import numpy as np
import pytest
import reference

from fxt_jax.params import presets, schema
from fxt_jax.sim.engine import simulate
from fxt_jax.sim.metrics import Status

CASES = [
    ("paper-case1", "fixed-time"),
    ("paper-case1-damped", "fixed-time"),
    ("paper-case1", "finite-time"),
    ("paper-case2", "fixed-time"),
    ("paper-case2-damped", "fixed-time"),
    ("paper-case2", "finite-time"),
]


def _compare(p, t1, dt=5e-4, tol_x=1e-5, grid=1e-3, integrator="rk4"):
    """The library's stored trajectory (RK4 at dt unless ``integrator`` says otherwise)
    against the reference on the grid."""
    d = schema.to_dict(p)
    ref = reference.simulate(d, d["plant_constants"], t1, grid)
    traj = simulate(p, t1=t1, dt=dt, integrator=integrator)
    assert int(traj.summary.status) != Status.DIVERGED, (
        "reference comparison needs a trajectory that does not diverge"
    )
    every = int(round(grid / dt))
    traj = jax.tree_util.tree_map(lambda a: np.asarray(a)[::every], traj._replace(summary=None))
    np.testing.assert_allclose(np.asarray(traj.t), ref["t"], atol=1e-9)
    err_x = np.max(np.abs(np.asarray(traj.x) - ref["x"]))
    assert err_x < tol_x, f"max |x - x_ref| = {err_x:.3e}"
    scale = lambda a: max(1.0, float(np.max(np.abs(a))))  # noqa: E731
    # u = sigma_{n+1} has an unbounded derivative where vartheta_n crosses 0 (sig^tau with
    # tau < 1), so state differences of 1e-6 show up in u amplified: a looser bound there.
    for key, tol in (
        ("chi_hat", 2e-4),
        ("psi_hat", 2e-4),
        ("phi", 2e-4),
        ("effort", 2e-4),
        ("u", 1e-3),
    ):
        err = np.max(np.abs(np.asarray(getattr(traj, key)) - ref[key])) / scale(ref[key])
        assert err < tol, f"{key}: relative max error {err:.3e}"


@pytest.mark.parametrize("name,controller", CASES)
def test_paper_cases_match_reference_over_20s(name, controller):
    _compare(presets.get(name).replace(controller=controller), t1=20.0)


def test_default_integrator_is_within_2e5_of_reference():
    """simulate's defaults (integrator auto: error-controlled steps), the finite-time law and
    the fixed-time law with the paper's case 2, whose sig^(1/5) makes the field rougher."""
    for p in (
        presets.get("paper-case2").replace(controller="finite-time"),
        presets.get("paper-case2-damped"),
    ):
        _compare(p, t1=20.0, dt=1e-3, tol_x=2e-5, integrator="auto")


def test_third_order_plant_matches_reference():
    _compare(presets.get("chain3"), t1=10.0)


def test_grid_rules_and_other_fuzzy_settings_match_reference():
    d = presets.as_dict("paper-case1-damped")
    d["fuzzy"] = {"centers": [-1.5, 0.0, 1.5], "width": 0.8, "rules": "grid"}
    _compare(schema.from_dict(d), t1=5.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_unseen_parameters_match_reference(seed):
    """Gains, plant constants and x0 drawn at random (inside the admissible ranges)."""
    rng = np.random.default_rng(1000 + seed)
    d = presets.as_dict("paper-case1")
    d.update(
        psi=float(rng.uniform(0.03, 0.5)),
        ell=float(rng.uniform(0.2, 1.0)),
        mu=float(rng.uniform(2, 20)),
        b=float(rng.uniform(-0.45, -0.1)),
        beta=float(rng.uniform(1.05, 1.5)),
        gamma=rng.uniform(0.5, 3, 2).tolist(),
        delta=rng.uniform(1, 4, 2).tolist(),
        observer_damping=rng.uniform(0, 3, 2).tolist(),
        chi_hat0=float(rng.uniform(0, 0.1)),
        x0=rng.uniform(-0.8, 0.8, 2).tolist(),
        psi_hat0=rng.uniform(-0.2, 0.2, 2).tolist(),
        plant_constants={
            "N": float(rng.uniform(0.8, 1.2)),
            "M": float(rng.uniform(0.5, 1.5)),
            "m": float(rng.uniform(0.8, 1.2)),
            "g": 9.81,
            "L": float(rng.uniform(0.8, 1.2)),
        },
    )
    d["controller"] = ["fixed-time", "finite-time"][seed % 2]
    _compare(schema.from_dict(d), t1=5.0)
