"""Batched parameter sweeps: one compile per sweep, every local device, optionally a Dask cluster.

Three layers, as for a single run: host-side planning and validation of every
member (:func:`plan_sweep`; nothing is compiled until every member's Config
has passed the config's own checks), one jitted batch layer
(:func:`solve_block`, lifted over the local devices with ``shard_map``), and
the packaging of all members into one ``xarray.Dataset`` with a ``sweep``
dimension. On a CPU, :func:`use_cpu_cores` makes each core a device.

Batching. Members are grouped into *blocks* of ``chunk_size``; a block is
integrated on one device in one diffrax solve. Two modes:

* ``"shared"`` (default): the block is folded into the state. One solve
  integrates ``(chunk_size, 3, n)`` arrays with one shared step size, whose
  error norm is the maximum over members of each member's RMS error (so
  every member meets the tolerances), the vector field and the constraint
  projection are ``vmap``-ed inside the step, and the saved observables are
  computed for all members at once. There is no batched ``while_loop``: the
  solver's control flow (accept/reject, saving, interpolation) runs once
  per step for the whole block, which is what makes it cheaper per member
  than a single run. A member whose state becomes non-finite is frozen (its
  rates set to zero, its error ignored) and reported as ``nonfinite`` at
  that time; the others go on. The cost: every member of a block takes the
  block's steps (the smallest any member needs), and ``solver.max_steps``
  counts for the block.
* ``"independent"``: ``jax.vmap`` of :func:`esail_jax._drivers.simulate.solve`:
  per-member step-size control and status, as in a single run (which
  restarts its controller every ``SEGMENT_STEPS`` steps, so beyond those the
  two agree to the tolerance, not bitwise: 1.2e-5 of a 0.1 rad/s spin over
  a 14 000-step deploying run), but several times slower per member on a CPU (the batched
  ``while_loop`` evaluates every ``cond`` branch as a ``select``, copies the
  saved buffers each step and runs until the slowest member ends).

Blocks are the unit of results: a member's output depends only on its block,
never on the number of devices or workers, so a sweep gives the same numbers
on one device, on four, or on a cluster.

Structural keys (``config.STRUCTURAL_KEYS``: those that change
:class:`esail_jax._model.system.Structure`, :class:`esail_jax._solvers.integrate.SolverOptions`
or the saved times) are refused with a message; run one sweep per structure.
Every member's saved observables go through the same failure checks as a
single run (:mod:`esail_jax._drivers.failures`: non-finite saves, ``solver.slack_time``,
``solver.constraint_tolerance``), each with its own status.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..._runtime import precision
from ..._runtime.progress import count_bar
from ..._runtime.signals import Watch, signals_caught, stop_requested
from ...config import Config, ConfigError
from .block import not_started
from .cluster import run_cluster
from .dataset import sweep_dataset
from .devices import block_size, pad_to_blocks, run_group
from .plan import plan_sweep, take

__all__ = ["sweep"]


def sweep(
    cfg: Config,
    vary: Mapping[str, Sequence],
    *,
    zip: bool = False,
    chunk_size: int | None = None,
    memory_budget: float | None = None,
    devices=None,
    cluster=None,
    progress: bool = False,
    mode: str = "shared",
    handle_signals: bool = False,
):
    """Run many members of one structure, batched, and return one ``xarray.Dataset``.

    Arguments:
        cfg: the base :class:`esail_jax.Config`.
        vary: dotted config key -> list of values, e.g.
            ``{"attitude.sail_angle_deg": [0, 15, 30], "hub.spin_rate": [0.004, 0.005]}``.
        zip: pair the lists element by element instead of the Cartesian product
            (first key slowest).
        chunk_size: members integrated together on one device (a block); the
            results of a member depend only on its block. Default: derived
            from ``memory_budget`` (bytes per device) or ``min(64, members per device)``.
        memory_budget: device memory a block may use (bytes), used when
            ``chunk_size`` is not given.
        devices: the local devices to split blocks over (default: all of
            ``jax.local_devices()``), one block per device per dispatch.
        cluster: a ``distributed.Client`` or a scheduler address: each group
            of blocks runs as a task on a Dask worker, on that worker's devices.
        progress: a progress bar over dispatched block groups (tqdm).
        mode: ``"shared"`` (one step size per block: fast) or ``"independent"``
            (``vmap`` of the single-run solve: per-member steps, slower).
        handle_signals: turn SIGINT/SIGTERM into a clean stop (local devices
            only): the running blocks end within 128 steps and keep what they
            computed (status ``interrupted``), blocks not started are
            ``interrupted`` at t = 0, and the Dataset is returned as usual.

    Returns:
        An ``xarray.Dataset`` with dimensions ``sweep``, ``time``, ...; a
        coordinate per varied key (named by the dotted key) along ``sweep``;
        every observable as ``(sweep, time, ...)``, NaN after each member's
        ``t_end``; ``status`` (one of :data:`STATUS`), ``message``, ``t_end``
        and ``num_steps`` per member. ``attrs`` hold the base config (TOML),
        ``vary`` (JSON), ``zip``, ``mode``, ``chunk_size``.

    Raises:
        ConfigError: bad sweep input (see :func:`plan_sweep`), before any compile.
    """
    precision.require()
    plan = plan_sweep(cfg, vary, zip=zip, mode=mode)
    began = time.perf_counter()
    signal_name = None
    if cluster is not None:
        out, chunk, n_dev = run_cluster(plan, cluster, chunk_size, memory_budget, progress)
    else:
        devices = tuple(jax.local_devices() if devices is None else devices)
        if not devices:
            raise ConfigError("sweep: no devices given")
        chunk = block_size(plan, chunk_size, memory_budget, len(devices))
        if handle_signals:
            plan = dataclasses.replace(plan, options=dataclasses.replace(plan.options, interruptible=True))
        with signals_caught(handle_signals):
            out, n_dev = _run_local(plan, chunk, devices, progress), len(devices)
            signal_name = (Watch.signal or "a signal") if Watch.stop.is_set() else None
    wall = time.perf_counter() - began
    ds = sweep_dataset(plan, out, chunk, n_dev, wall)
    if signal_name is not None and "interrupted" in ds["status"].values:
        ds.attrs["interrupted_by"] = signal_name
    return ds


def _run_local(plan, chunk, devices, progress):
    params, controls, n = pad_to_blocks(plan, chunk, 1)
    ts = jnp.asarray(plan.ts)
    blocks = n // chunk
    bar = count_bar(blocks, progress, "block")
    pieces = []
    for first in range(0, blocks, len(devices)):
        group = devices[: min(len(devices), blocks - first)]
        sl = slice(first * chunk, (first + len(group)) * chunk)
        pieces.append(run_group(plan.structure, plan.options, plan.mode, take(params, sl), take(controls, sl), ts, group))
        if bar is not None:
            bar.update(len(group))
        if stop_requested():  # only ever set while signals_caught is active
            pieces.append(not_started(pieces[0], n - sl.stop))
            break
    if bar is not None:
        bar.close()
    return jax.tree.map(lambda *xs: np.concatenate(xs)[: plan.size], *pieces)
