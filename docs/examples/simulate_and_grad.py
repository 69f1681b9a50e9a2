"""Simulate the paper's case 1 with the damped observer, then differentiate through the loop.

Run from the repository root (or with fxt-jax installed):

    python docs/examples/simulate_and_grad.py

Its output, from one run, is docs/examples/simulate_and_grad.out.txt.
"""

import jax

jax.config.update("jax_enable_x64", True)  # float64, as the command line uses

import fxt_jax  # noqa: E402

p = fxt_jax.presets.get("paper-case1-damped")  # a ParamSet pytree

# one stored trajectory, 20 s at RK4 dt = 1e-3 (what `fxt simulate` runs)
traj = fxt_jax.simulate(p, t1=20.0, dt=1e-3)
print("paper-case1-damped, 20 s:")
for key, value in fxt_jax.summary_to_dict(traj.summary).items():
    print(f"  {key}: {value}")


# the control effort over a 2 s horizon as a function of the parameter set
def effort(q):
    return fxt_jax.summarize(q, t1=2.0, dt=1e-3).effort


g = jax.grad(effort)(p)  # a ParamSet of the same structure: one derivative per leaf
print(f"effort over 2 s: {float(effort(p)):.6g}")
print("d effort / d gain:")
for name in ("psi", "ell", "b", "delta"):
    print(f"  {name}: {jax.numpy.asarray(getattr(g, name))}")
