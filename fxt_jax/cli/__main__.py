"""``python -m fxt_jax.cli``: the same as the ``fxt`` executable."""

from fxt_jax.cli import console

console()
