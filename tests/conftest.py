"""Shared pytest setup: the model is float64 everywhere (docs/model.md), the suite's
compiled executables are cached in a directory of its own, shared by its workers, and
compiled functions are dropped before a test once the process holds too much memory or too
many memory mappings."""

import gc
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
"""Bytes of resident memory above which the compiled functions held so far are dropped."""

MAP_LIMIT = 32_000
"""Memory mappings of this process above which the compiled functions held so far are dropped.

Each program XLA:CPU compiles maps its code in ~2 000-3 000 regions (measured: a Floquet
solve of the 12 x 2 sail adds 3 000), and Linux refuses a process more than
``vm.max_map_count`` (65 530 by default): a pytest worker that has compiled some twenty
programs then aborts inside XLA (seen while it serialized an executable for the cache), for
lack of mappings, not of memory. Dropping them (``jax.clear_caches``) unmaps them; tests
that share a structure (tests/sails.py) still share its compile while the process stays
below both limits."""


def _resident_bytes():
    """This process's resident memory (bytes), or 0 where /proc is not there."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _mappings():
    """How many memory mappings this process holds, or 0 where /proc is not there."""
    try:
        with open("/proc/self/maps") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return 0


@pytest.fixture(autouse=True)
def _bounded_memory():
    if _resident_bytes() > RESIDENT_LIMIT or _mappings() > MAP_LIMIT:
        jax.clear_caches()
        gc.collect()
    yield


def pytest_collection_modifyitems(config, items):
    """Leave out the ``covered_by_slow`` tests when the slow tests run: a slow test of the same case asserts
    what they do and more (the fast suite, ``-m "not slow"``, keeps them)."""
    if "not slow" in (config.getoption("markexpr") or ""):
        return
    covered = [item for item in items if item.get_closest_marker("covered_by_slow")]
    if covered:
        config.hook.pytest_deselected(items=covered)
        items[:] = [item for item in items if not item.get_closest_marker("covered_by_slow")]
