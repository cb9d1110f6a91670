"""Compiling once: JAX's persistent compilation cache, and what a compile costs.

A solve of the paper's sail takes ~25 s to compile on a 2-core CPU, and
every new process compiles anew unless the executable is cached on disk.
When the numerical core is first imported (:mod:`esail_jax._runtime.precision`),
:func:`configure_cache` points JAX's persistent compilation cache at a
directory of the user's cache (``~/.cache/esail_jax/xla`` on Linux,
bounded to :data:`MAX_BYTES`), so a second run of the same structure in a
new process loads its executable instead of compiling it. The environment
variable ``ESAIL_JAX_CACHE`` chooses: unset, that directory; a path, that
directory; ``off`` (or ``0``, ``false``, ``no``), no cache. A cache the
user configured for JAX (``JAX_COMPILATION_CACHE_DIR``) is left as it is.
Set it before the process first compiles: JAX reads it once.

JAX refuses to cache an executable that calls the host, so the solves of
single runs hold no host callback (:mod:`esail_jax._drivers.simulate` watches them
between segments, and :func:`esail_jax._solvers.integrate.integrate` turns diffrax's
run-time input checks into NaNs); nor do sweeps run without signal
handling. ``esail sweep`` and tuning ask the host from inside their solves
whether to stop, so they compile in every process.
"""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager

import jax

__all__ = ["CompileClock", "MAX_BYTES", "cache_directory", "chosen_directory", "configure_cache"]

ENVIRONMENT = "ESAIL_JAX_CACHE"
OFF = ("off", "0", "false", "no")
MAX_BYTES = 2 * 2**30
"""The cache's size bound (bytes): JAX evicts the least recently used entries beyond it (a solve is ~1 MB)."""


def default_directory() -> str:
    """The user's cache directory for compiled executables (platformdirs' ``user_cache_dir``)."""
    import platformdirs

    return os.path.join(platformdirs.user_cache_dir("esail_jax"), "xla")


def chosen_directory(setting: str | None, jax_directory: str | None) -> str | None:
    """The cache directory that ``ESAIL_JAX_CACHE = setting`` asks for (None: off), unless JAX already has one."""
    if jax_directory:
        return jax_directory
    if setting is not None and setting.strip().lower() in OFF:
        return None
    return os.path.expanduser(setting) if setting else default_directory()


def configure_cache() -> str | None:
    """Turn the persistent compilation cache on as ``ESAIL_JAX_CACHE`` says; return its directory (None: off)."""
    path = chosen_directory(os.environ.get(ENVIRONMENT), jax.config.jax_compilation_cache_dir)
    if path is None or path == jax.config.jax_compilation_cache_dir:
        return path
    jax.config.update("jax_compilation_cache_dir", path)
    if jax.config.jax_compilation_cache_max_size == -1:
        jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)  # also makes writes take a file lock
    return path


def cache_directory() -> str | None:
    """The directory of the persistent compilation cache in use (None: off)."""
    if not jax.config.jax_enable_compilation_cache:
        return None
    return jax.config.jax_compilation_cache_dir or None


_COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
_CACHE_HIT = "/jax/compilation_cache/cache_hits"


class CompileClock:
    """Wall time (s) spent tracing, lowering and compiling (or loading from the cache) inside :meth:`timing` blocks.

    Nested traces (a jitted function traced inside another) overlap, so the
    clock adds up the union of JAX's reported time spans, not their sum.
    ``loaded`` counts the executables the blocks took from the persistent cache.
    """

    def __init__(self):
        self.spans: list[tuple[float, float]] = []
        self.loaded = 0
        self._lock = threading.Lock()

    def _record(self, event, start, end, **kwargs):
        if event in _COMPILE_EVENTS:
            with self._lock:
                self.spans.append((start, end))

    def _count(self, event, **kwargs):
        if event == _CACHE_HIT:
            with self._lock:
                self.loaded += 1

    @contextmanager
    def timing(self):
        """Record the compile spans and cache hits of the block."""
        jax.monitoring.register_event_time_span_listener(self._record)
        jax.monitoring.register_event_listener(self._count)
        try:
            yield self
        finally:
            jax.monitoring.unregister_event_time_span_listener(self._record)
            jax.monitoring.unregister_event_listener(self._count)

    @property
    def seconds(self) -> float:
        """The union of the recorded spans (s)."""
        total, reach = 0.0, -float("inf")
        for start, end in sorted(self.spans):
            if end > reach:
                total += end - max(start, reach)
                reach = end
        return total
