"""The tuned controller as code a real loop runs, checked against the simulation.

* :class:`Controller` (:mod:`fxt_jax.export.controller`): the sampled-data law as a numpy
  object, ``reset(y0)`` and ``step(y) -> u``, for a Python real-time loop; for the paper's
  two laws and the baselines (PID, ADRC, super-twisting: :mod:`fxt_jax.export.baselines`).
* :mod:`fxt_jax.export.c_code`, :mod:`fxt_jax.export.c_baselines`,
  :mod:`fxt_jax.export.c_programs`: a header-only C99 controller and the programs that test
  and time it.
* :mod:`fxt_jax.export.golden`: golden vectors from the JAX sampled-data loop.
"""

from fxt_jax.export import baselines as _baselines  # noqa: F401 (registers the baselines' laws)
from fxt_jax.export.controller import Controller, ControllerState, Gains, gains

__all__ = ["Controller", "ControllerState", "Gains", "gains"]
