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

XLA:CPU's newer fusion emitters and its expensive LLVM passes add about half
again to the compile of a solve here and make its steps no faster:
:func:`configure_codegen` turns both off through ``XLA_FLAGS`` for the
jaxlib versions measured (:data:`CODEGEN_JAXLIB`), unless the user's
``XLA_FLAGS`` already sets either, or ``ESAIL_JAX_CODEGEN=default`` asks for
XLA's own choice (docs/performance.md). Like the cache, it takes effect
only if set before the process first compiles.

Before JAX can look an executable up it must trace and lower the function
(~3 s each for the paper's start and solve), which is most of a cached
start. :func:`stored` keeps a function's lowered program (StableHLO, by
``jax.export``) in ``programs/`` of the cache's directory, keyed by
everything that decides it, so a later process calls it without tracing; its executable
still comes from the persistent cache. ``es.simulate`` runs its start and
its segments through it.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

import equinox as eqx
import jax

__all__ = ["CODEGEN_FLAGS", "CompileClock", "MAX_BYTES", "STORE_FILES", "cache_directory", "chosen_directory",
           "code_version", "codegen_flags", "configure_cache", "configure_codegen", "store_directory", "stored"]

log = logging.getLogger(__name__)

ENVIRONMENT = "ESAIL_JAX_CACHE"
OFF = ("off", "0", "false", "no")
MAX_BYTES = 2 * 2**30
"""The cache's size bound (bytes): JAX evicts the least recently used entries beyond it (a solve is ~1 MB)."""


def default_directory() -> str:
    """The user's cache directory for compiled executables (platformdirs' ``user_cache_dir``)."""
    import platformdirs

    return os.path.join(platformdirs.user_cache_dir("esail_jax"), "xla")


def chosen_directory(setting: str | None, jax_directory: str | None, threads: str | None = None) -> str | None:
    """The cache directory that ``ESAIL_JAX_CACHE = setting`` asks for (None: off), unless JAX already has one.

    ``threads``: ``NPROC`` where set (:mod:`esail_jax._runtime.threads`). XLA:CPU fixes a program's
    parallel code, and with it the round-off of its sums, for the thread pool it compiles with, and
    JAX's cache keys do not hold the pool's size; so a process with ``NPROC`` set keeps its
    executables in a directory of their own, ``-threads<NPROC>`` appended to the chosen one.
    """
    if jax_directory:
        return jax_directory
    if setting is not None and setting.strip().lower() in OFF:
        return None
    path = os.path.expanduser(setting) if setting else default_directory()
    threads = (threads or "").strip()
    return f"{path.rstrip(os.sep)}-threads{threads}" if threads else path


def configure_cache() -> str | None:
    """Turn the persistent compilation cache on as ``ESAIL_JAX_CACHE`` says; return its directory (None: off)."""
    path = chosen_directory(os.environ.get(ENVIRONMENT), jax.config.jax_compilation_cache_dir,
                            os.environ.get("NPROC"))
    if path is None or path == jax.config.jax_compilation_cache_dir:
        return path
    jax.config.update("jax_compilation_cache_dir", path)
    if jax.config.jax_compilation_cache_max_size == -1:
        jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)  # also makes writes take a file lock
    return path


CODEGEN_FLAGS = ("--xla_cpu_use_fusion_emitters=false", "--xla_llvm_disable_expensive_passes=true")
"""XLA flags that shorten a solve's compile on CPU by about a third and leave its step time as it is
(the paper's case, 1 200 s, medians of interleaved fresh processes: compile 30.8 -> 21.1 s, run 1.47 s
either way; docs/performance.md)."""

CODEGEN_JAXLIB = ((0, 10), (0, 11))
"""The jaxlib versions (from, to: major, minor) whose XLA has :data:`CODEGEN_FLAGS` and where they
were measured; XLA aborts on an unknown flag, so other versions get XLA's defaults."""

CODEGEN_ENVIRONMENT = "ESAIL_JAX_CODEGEN"


def codegen_flags(xla_flags: str, setting: str | None, jaxlib_version: str) -> str:
    """``XLA_FLAGS`` with :data:`CODEGEN_FLAGS` appended, or ``xla_flags`` as it is where the user set
    either flag, ``ESAIL_JAX_CODEGEN`` (``setting``) is ``default``, or jaxlib is not in :data:`CODEGEN_JAXLIB`."""
    try:
        version = tuple(int(part) for part in jaxlib_version.split(".")[:2])
    except ValueError:
        return xla_flags
    low, high = CODEGEN_JAXLIB
    names = [flag.split("=")[0] for flag in CODEGEN_FLAGS]
    if (setting or "").strip().lower() == "default" or not low <= version < high or any(n in xla_flags for n in names):
        return xla_flags
    return " ".join([xla_flags.strip(), *CODEGEN_FLAGS]).strip()


def configure_codegen() -> str:
    """Set ``XLA_FLAGS`` as :func:`codegen_flags` says (before the backend starts, or it has no effect); return it."""
    flags = codegen_flags(os.environ.get("XLA_FLAGS", ""), os.environ.get(CODEGEN_ENVIRONMENT),
                          metadata.version("jaxlib"))
    if flags:
        os.environ["XLA_FLAGS"] = flags
    return flags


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


# --------------------------------------------------------------------------
# Lowered programs kept across processes

STORE_FILES = 64
"""The store keeps the most recently used this many programs (the paper's solve is ~0.2 MB)."""

HELD_PROGRAMS = 8
"""A process holds the programs of this many most recently called keys per function (each holds its module)."""

_VERSIONED = ("jax", "jaxlib", "equinox", "diffrax", "lineax", "optimistix")


@functools.cache
def code_version() -> str:
    """A digest of what a lowered program depends on besides its inputs: this package's sources,
    the versions of JAX and the libraries it traces through, ``XLA_FLAGS``, x64 and the backend."""
    digest = hashlib.sha256()
    for source in sorted(Path(__file__).resolve().parent.parent.rglob("*.py")):
        digest.update(source.read_bytes())
    for name in _VERSIONED:
        digest.update(f"{name}={metadata.version(name)};".encode())
    digest.update(f"{os.environ.get('XLA_FLAGS', '')};{jax.config.jax_enable_x64};{jax.default_backend()}".encode())
    return digest.hexdigest()


def store_directory() -> Path | None:
    """The directory of the program store: ``programs/`` in the compilation cache's directory (None: the
    cache is off or not a local directory). JAX's cache keeps only files of its own names there."""
    cache = cache_directory()
    return None if cache is None or "://" in cache else Path(cache) / "programs"


def stored(fn: Callable) -> Callable:
    """``fn`` (a function of pytrees returning dicts, tuples and lists of arrays) jitted, its lowered
    program kept in :func:`store_directory` and called from there by a later process without tracing.

    The arrays of the arguments are traced; everything else in them is
    static and, with their shapes and dtypes, :func:`code_version` and
    ``fn``'s name, keys the stored program. Where a static input has no
    stable text (a Python callable: its text holds an address), where the
    cache is off, or where JAX cannot export the program, the call is an
    ordinary jit. Results are those of ``jax.jit(fn)`` to the bit.
    """
    programs: OrderedDict = OrderedDict()
    unkeyed = eqx.filter_jit(fn)  # for static inputs that cannot key a dict

    @functools.wraps(fn)
    def call(*args):
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, dynamic_tree = jax.tree.flatten(dynamic)
        key = (dynamic_tree, jax.tree.structure(static), tuple(jax.tree.leaves(static)),
               tuple((leaf.shape, leaf.dtype) for leaf in leaves))
        try:
            program = programs.get(key)
        except TypeError:  # an unhashable static input
            return unkeyed(*args)
        if program is None:
            program = programs[key] = _program(fn, key, dynamic_tree, static, leaves)
            while len(programs) > HELD_PROGRAMS:
                programs.popitem(last=False)
        programs.move_to_end(key)
        return program(*leaves)

    return call


def _program(fn, key, dynamic_tree, static, leaves) -> Callable:
    """The jitted program of ``fn`` for one key: loaded from the store, or traced (and stored)."""

    def flat(*arrays):
        return fn(*eqx.combine(jax.tree.unflatten(dynamic_tree, arrays), static))

    directory, text = store_directory(), repr(key)
    if directory is None or " at 0x" in text:
        return jax.jit(flat)
    name = f"{fn.__module__}.{fn.__qualname__}"
    path = directory / f"{name}-{hashlib.sha256((code_version() + name + text).encode()).hexdigest()[:32]}.bin"
    if path.exists():
        try:
            program = jax.export.deserialize(bytearray(path.read_bytes()))
            path.touch()
            return jax.jit(program.call)
        except Exception as error:  # a damaged or foreign file: trace anew and replace it
            log.warning("esail: ignoring the stored program %s (%s)", path, error)
    try:
        program = jax.export.export(jax.jit(flat))(*(jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves))
        _keep(path, program.serialize())
    except Exception as error:  # JAX cannot export it (a host callback): an ordinary jit
        log.debug("esail: %s not stored (%s)", name, error)
        return jax.jit(flat)
    return jax.jit(program.call)


def _keep(path: Path, data: bytes) -> None:
    """Write ``data`` at ``path`` atomically, then drop all but the :data:`STORE_FILES` most recently used programs."""
    from .._io.files import write_atomically

    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda tmp: Path(tmp).write_bytes(data))
    kept = sorted(path.parent.glob("*.bin"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in kept[STORE_FILES:]:
        old.unlink(missing_ok=True)
