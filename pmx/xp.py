"""Array-namespace dispatch: the same function body serves numpy arrays and jax arrays/tracers."""

from __future__ import annotations

import numpy as np


def xp_of(*arrays):
    """``jax.numpy`` if any argument is a jax array (or tracer), else ``numpy``."""
    for a in arrays:
        if type(a).__module__.startswith(("jax", "jaxlib")):
            import jax.numpy as jnp
            return jnp
    return np
