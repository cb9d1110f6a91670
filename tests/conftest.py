"""Shared pytest setup: the model is float64 everywhere (MODEL.md).

XLA:CPU's multi-threaded Eigen pool was seen to wedge forever (every worker
idle, the main thread in BlockUntilReady) on the vmapped reverse-mode
gradients of tests/test_gradients.py late in a full-suite run; the known
workaround is single-threaded Eigen, set before JAX starts.
"""

import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
