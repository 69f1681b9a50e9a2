"""Test configuration: float64 everywhere and no implicit rank promotion (diffrax's habit).

x64 is set once here, never flipped inside a test; float32 runs go through a subprocess or
an explicit dtype argument.
"""

import atexit
import os
import shutil
import sys
import tempfile

# the command line keeps compiled programs (fxt_jax.hostconfig.enable_compilation_cache): the
# suite, and every process it starts, shares one fresh folder instead of the user's cache
_CACHE = tempfile.mkdtemp(prefix="fxt-test-xla-cache-")
os.environ["FXT_COMPILATION_CACHE"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

sys.path.insert(0, os.path.dirname(__file__))
