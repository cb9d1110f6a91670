"""Sweep blocks over the local devices: the CPU split into devices, ``shard_map``, block sizing."""

from __future__ import annotations

import functools
import os

import jax
import numpy as np

from ..._io.variables import saved_floats
from ...config import ConfigError
from .block import block, block_starts, solve_block
from .plan import take

__all__ = ["block_size", "member_bytes", "pad_to_blocks", "run_chunk", "run_group", "usable_cores", "use_cpu_cores"]

_DEFAULT_CHUNK = 64


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask; all of them where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def use_cpu_cores(count: int | None = None) -> int:
    """Split the host CPU into ``count`` JAX devices, so that a sweep runs ``count`` blocks at once.

    XLA:CPU runs most of a block's operations on one core (only the larger
    fused ones spread over threads), and a sweep runs one block per device
    at a time, so on a CPU the cores share a sweep's work fully only as
    separate devices (64 members of docs/performance.md's small sail
    as two blocks of 32 on two cores: 1.7-1.9x faster than one block of 64
    on one device). Call it before JAX has run anything (right
    after ``import esail_jax``); it has no effect on GPU or TPU devices.
    A sweep's numbers depend on its blocks only, not on how many run at once.

    Arguments:
        count: devices, >= 1 (default: :func:`usable_cores`).

    Returns:
        The number of CPU devices set.

    Raises:
        ConfigError: ``count`` below 1, or JAX has already started its CPU
            backend (the count can no longer change in this process).
    """
    count = usable_cores() if count is None else int(count)
    if count < 1:
        raise ConfigError(f"cpu cores = {count}: must be >= 1")
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:
        raise ConfigError(
            f"cpu cores = {count}: JAX has already started in this process, so its CPU devices are fixed "
            f"({len(jax.devices('cpu'))}); split the CPU before running anything, right after import"
        ) from None
    return count


@functools.cache
def _sharded(structure, options, mode, devices):
    """``solve_block`` over ``len(devices)`` blocks at once, one block per device (``shard_map``)."""
    from jax.sharding import AxisType, PartitionSpec

    mesh = jax.make_mesh((len(devices),), ("sweep",), axis_types=(AxisType.Auto,), devices=devices)
    spec = PartitionSpec("sweep")
    fn = _shard_map(
        functools.partial(block, structure, options, mode),
        mesh=mesh, in_specs=(spec, spec, PartitionSpec(), spec), out_specs=spec,
    )
    return jax.jit(fn)


def _shard_map(fn, **kw):
    if hasattr(jax, "shard_map"):
        return jax.shard_map(fn, check_vma=False, **kw)
    from jax.experimental.shard_map import shard_map  # older JAX

    return shard_map(fn, check_rep=False, **kw)


def _starts_on(structure, options, params, controls, devices):
    """:func:`block_starts` of ``len(devices)`` equal blocks, each on its own device (they run at once); numpy."""
    size = jax.tree.leaves(params)[0].shape[0] // len(devices)
    parts = []
    for k, device in enumerate(devices):
        sl = slice(k * size, (k + 1) * size)
        block = jax.device_put((take(params, sl), take(controls, sl)), device)
        parts.append(block_starts(structure, options, *block))
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *parts)


def run_group(structure, options, mode, params, controls, ts, devices):
    """Run ``len(devices)`` blocks (leading axis ``len(devices) * B``) and return numpy arrays."""
    if len(devices) == 1:
        with jax.default_device(devices[0]):
            out = solve_block(structure, options, mode, params, controls, ts,
                              block_starts(structure, options, params, controls))
    else:
        out = _sharded(structure, options, mode, tuple(devices))(
            params, controls, ts, _starts_on(structure, options, params, controls, devices))
    return jax.tree.map(np.asarray, out)


def run_chunk(structure, options, mode, params, controls, ts, chunk_size):
    """Run whole blocks of ``chunk_size`` on every local device; numpy in, numpy out.

    This is what a cluster worker executes. ``params``/``controls`` leaves
    have a multiple of ``chunk_size`` members.
    """
    devices = tuple(jax.local_devices())
    n = jax.tree.leaves(params)[0].shape[0]
    blocks = n // chunk_size
    pieces = []
    for first in range(0, blocks, len(devices)):
        group = devices[: min(len(devices), blocks - first)]
        lo, hi = first * chunk_size, (first + len(group)) * chunk_size
        sl = slice(lo, hi)
        pieces.append(run_group(structure, options, mode, take(params, sl), take(controls, sl), ts, group))
    return jax.tree.map(lambda *xs: np.concatenate(xs), *pieces)


def member_bytes(structure, n_times: int) -> int:
    """Estimated device memory of one member (bytes): saved states and observables, solver stages, mass matrices."""
    state = 2 * 3 * structure.n_points
    return 8 * (n_times * (2 * saved_floats(structure) + state) + 40 * state + 4 * structure.n_points**2)


def block_size(plan, chunk_size, memory_budget, n_devices) -> int:
    if chunk_size is not None:
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise ConfigError(f"sweep chunk_size = {chunk_size!r}: must be an integer >= 1")
        return chunk_size
    per_device = -(-plan.size // n_devices)
    if memory_budget is not None:
        if isinstance(memory_budget, bool) or not isinstance(memory_budget, (int, float)) or not memory_budget > 0:
            raise ConfigError(f"sweep memory_budget = {memory_budget!r}: must be a number of bytes > 0")
        fit = int(memory_budget // member_bytes(plan.structure, len(plan.ts)))
        if fit < 1:
            raise ConfigError(f"sweep memory_budget = {memory_budget!r}: one member needs about "
                              f"{member_bytes(plan.structure, len(plan.ts))} bytes")
        return max(1, min(fit, per_device))
    return max(1, min(_DEFAULT_CHUNK, per_device))


def pad_to_blocks(plan, chunk_size, multiple):
    """Stacked inputs padded (with copies of each block's first member) to whole blocks, then to ``multiple`` blocks."""
    n = plan.size
    index = list(range(n))
    last = n - n % chunk_size if n % chunk_size else None
    if last is not None:
        index += [last] * (chunk_size - n % chunk_size)
    blocks = len(index) // chunk_size
    extra = (-blocks) % multiple
    index += [0] * (extra * chunk_size)
    index = np.asarray(index)
    return take(plan.params, index), take(plan.controls, index), len(index)
