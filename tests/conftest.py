"""Shared pytest setup: the model is float64 everywhere (docs/model.md), the suite's
compiled executables are cached in a directory of its own, shared by its workers, and
compiled functions are dropped between test modules once the process holds too much memory."""

import os
import tempfile

import jax
import pytest

jax.config.update("jax_enable_x64", True)

CACHE = os.path.join(tempfile.gettempdir(), f"esail-jax-tests-{os.environ.get('PYTEST_XDIST_TESTRUNUID', os.getpid())}")
"""The persistent compilation cache of this run of the suite (esail_jax._runtime.compilation): empty at
the start, so every run compiles what it first needs as a fresh machine does, and never the
user's own cache. Set before esail_jax is imported, which reads it."""
os.environ["ESAIL_JAX_CACHE"] = CACHE

RESIDENT_LIMIT = 6 * 2**30
"""Bytes of resident memory above which the compiled functions of earlier modules are dropped.

Each pytest worker compiles a few hundred solves; XLA:CPU can abort while compiling in a
worker that holds many of them (not for lack of the machine's memory), and dropping them
between modules avoids it. Modules on one worker that share a structure (tests/sails.py)
still share its compile while the process stays below the limit."""


def _resident_bytes():
    """This process's resident memory (bytes), or 0 where /proc is not there."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


@pytest.fixture(autouse=True, scope="module")
def _bounded_memory():
    if _resident_bytes() > RESIDENT_LIMIT:
        jax.clear_caches()
    yield
