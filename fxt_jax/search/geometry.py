"""Where the falsifier's points may go: the projection onto a box, a ball or a shell."""

from __future__ import annotations

import jax.numpy as jnp

from fxt_jax.analysis.initial_states import Sampling


def project(x, region: Sampling):
    """The nearest point of the region (box: clip; ball or shell: radial)."""
    return projected(x, region.kind, region.r0, region.r1)


def projected(x, kind: str, r0, r1):
    """:func:`project` onto a region given by its kind and radii (which may be traced)."""
    if kind == "box":
        return jnp.clip(x, -r1, r1)
    norm = jnp.linalg.norm(x, axis=-1, keepdims=True)
    safe = jnp.where(norm > 0, norm, 1.0)
    direction = jnp.where(norm > 0, x / safe, jnp.eye(x.shape[-1])[0])
    return direction * jnp.clip(norm, r0, r1)
