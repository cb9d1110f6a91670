"""Float64 and the compilation cache, in one place.

The model needs double precision (positions of metres on top of a reference
orbit of 1 au, strains of 1e-6). Importing the numerical core
(:mod:`esail_jax._model.system`, which every simulation path imports first) turns
on ``jax_enable_x64`` once, here; the entry points (:func:`esail_jax._drivers.simulate`,
:func:`esail_jax._drivers.simulate.solve`, :func:`esail_jax._drivers.sweep`,
:func:`esail_jax._drivers.gradients.observables_fn`) call :func:`require` so that a
caller who turned it off again gets a clear error instead of float32 results.
The same import turns on the persistent compilation cache
(:func:`esail_jax._runtime.compilation.configure_cache`) and sets XLA's CPU code
generation (:func:`esail_jax._runtime.compilation.configure_codegen`), before anything compiles.
"""

import jax
import jax.numpy as jnp
import numpy as np

from . import compilation

jax.config.update("jax_enable_x64", True)
compilation.configure_codegen()
compilation.configure_cache()


def require():
    """Raise ``RuntimeError`` if ``jax_enable_x64`` has been turned off since esail_jax was imported."""
    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            "esail_jax needs float64, but jax_enable_x64 is off (something ran "
            "jax.config.update('jax_enable_x64', False) after importing esail_jax); "
            "turn it back on with jax.config.update('jax_enable_x64', True)"
        )


def float64(x):
    """A float64 leaf for a parameter field: numpy when built on the host from numbers, else a JAX array.

    A JAX array per field would cost a device dispatch each (~0.1 ms; a
    sweep plans ~50 fields per member); jit takes numpy leaves as it takes
    JAX arrays (the same abstract values, so no retrace).
    """
    if isinstance(x, jax.Array):  # a device array or a tracer
        return jnp.asarray(x, dtype=jnp.float64)
    return np.asarray(x, dtype=np.float64)
