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
* ``"independent"``: ``jax.vmap`` of :func:`esail_jax.simulate.solve`:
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
:class:`esail_jax.system.Structure`, :class:`esail_jax.integrate.SolverOptions`
or the saved times) are refused with a message; run one sweep per structure.
Every member's saved observables go through the same failure checks as a
single run (:mod:`esail_jax.failures`: non-finite saves, ``solver.slack_time``,
``solver.constraint_tolerance``), each with its own status.
"""

from __future__ import annotations

import builtins
import dataclasses
import functools
import itertools
import json
import math
import os
import time
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import config as config_mod
from . import precision, rosenbrock, stiffness
from .config import STRUCTURAL_KEYS, Config, ConfigError
from .dynamics import project, vector_field
from .failures import FailureMonitor, settle
from .integrate import STATUS, Controls, integrate, jump_times, outcome
from .model import Model, model_from_config
from .observables import observe
from .simulate import solve, start
from .system import Params, assemble
from .variables import DESCRIPTIONS, DIMS, UNITS
from .watch import Watch, signals_caught, stop_requested
from ._callable import make_callable

__all__ = ["STATUS", "STRUCTURAL_KEYS", "BlockResult", "SweepPlan", "plan_sweep", "solve_block", "sweep",
           "use_cpu_cores"]

MODES = ("shared", "independent")

_NONFINITE = STATUS.index("nonfinite")

_SHARED_STEP_KEYS = frozenset({"solver.rtol", "solver.atol", "solver.dt0"})
"""Keys a ``"shared"`` block cannot vary: its members share one step-size controller."""

_DEFAULT_CHUNK = 64
_KILL_FLOOR = 1e-10  # a member still failing at steps <= this fraction of the duration is frozen


# --------------------------------------------------------------------------
# Planning and validation (host only, nothing compiled)


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    """Every member of a sweep, validated; built by :func:`plan_sweep`."""

    base: Config
    keys: tuple[str, ...]
    values: tuple[tuple, ...]  # values[i][k]: member i's value of keys[k]
    zip: bool
    mode: str
    configs: tuple[Config, ...]
    structure: object
    options: object
    params: Params  # stacked: every leaf (members,)
    controls: Controls  # stacked: every leaf (members,)
    ts: np.ndarray

    @property
    def size(self) -> int:
        return len(self.configs)


def _as_values(key: str, values) -> list:
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise ConfigError(f"sweep key {key}: expected a list of values, got {type(values).__name__} {values!r}")
    values = [v.item() if isinstance(v, np.generic) else v for v in values]
    if not values:
        raise ConfigError(f"sweep key {key}: the list of values is empty")
    return values


def _check_key(cfg: Config, key: str, mode: str) -> None:
    try:
        cfg[key]
    except KeyError as err:
        raise ConfigError(f"sweep key: {err.args[0]}") from None
    if key in STRUCTURAL_KEYS:
        raise ConfigError(
            f"sweep key {key} is structural (it changes array shapes, the compiled code or the saved "
            "times), so it cannot vary within one compiled sweep: run one sweep per value"
        )
    if mode == "shared" and key in _SHARED_STEP_KEYS:
        raise ConfigError(
            f"sweep key {key}: the members of a mode='shared' block share one step-size controller; "
            "vary it with mode='independent'"
        )


def plan_sweep(cfg: Config, vary: Mapping[str, Sequence], *, zip: bool = False, mode: str = "shared") -> SweepPlan:
    """Validate a sweep and build every member, without compiling anything.

    Arguments:
        cfg: the base :class:`esail_jax.Config`.
        vary: dotted config key -> list of values.
        zip: pair the lists element by element (equal lengths) instead of
            taking their Cartesian product (first key slowest).
        mode: ``"shared"`` or ``"independent"`` (see the module docstring).

    Raises:
        ConfigError: an unknown or structural key, an empty or mismatched
            list, or a member whose Config is refused (the message names the
            key, the value and the allowed range, and the member).
    """
    if mode not in MODES:
        raise ConfigError(f"sweep mode {mode!r}: must be one of {', '.join(map(repr, MODES))}")
    if not isinstance(vary, Mapping) or not vary:
        raise ConfigError("sweep: vary must map at least one 'section.key' to a list of values")
    keys = tuple(vary)
    lists = []
    for key in keys:
        _check_key(cfg, key, mode)
        lists.append(_as_values(key, vary[key]))
    if zip:
        lengths = {k: len(v) for k, v in builtins.zip(keys, lists)}
        if len(set(lengths.values())) > 1:
            detail = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise ConfigError(f"sweep with zip=True needs equally long value lists: {detail}")
        rows = list(builtins.zip(*lists))
    else:
        rows = list(itertools.product(*lists))
    configs, models = [], []
    for i, row in enumerate(rows):
        changes = dict(builtins.zip(keys, row))
        try:
            member = cfg.replace(**changes)
        except ConfigError as err:
            where = ", ".join(f"{k}={v!r}" for k, v in changes.items())
            raise ConfigError(f"{err} (sweep member {i}: {where})") from None
        configs.append(member)
        models.append(model_from_config(member))
    first = models[0]
    structure, options, controls0, ts = first.structure, first.options, first.controls, first.ts
    for i, m in enumerate(models):
        if m.structure != structure or m.options != options or m.ts.shape != ts.shape or not np.array_equal(m.ts, ts):
            raise ConfigError(f"sweep member {i} changes the model structure or the saved times; run one sweep per structure")
        if mode == "shared" and any(float(getattr(m.controls, f)) != float(getattr(controls0, f))
                                    for f in ("duration", "dt0", "rtol", "atol")):
            raise ConfigError(f"sweep member {i} changes the integrator controls, which a mode='shared' block shares")
    if mode == "shared" and getattr(structure, "deployment", False):
        raise ConfigError("sweep: deployment.enabled = true is not supported in mode='shared'; use mode='independent'")
    base_model = model_from_config(cfg)
    for key, values in builtins.zip(keys, lists):
        for value in (v for v in values if _differs(v, cfg[key])):
            try:
                alone = model_from_config(cfg.replace(**{key: value}))
            except ConfigError:
                continue
            if _same_model(alone, base_model):
                raise ConfigError(f"sweep key {key} has no effect on the simulated model in this version")
            break
    stacked = _stack([m.params for m in models])
    stacked_controls = _stack([m.controls for m in models])
    return SweepPlan(cfg, keys, tuple(rows), bool(zip), mode, tuple(configs), structure, options,
                     stacked, stacked_controls, np.asarray(ts, float))



def _differs(a, b) -> bool:
    return not (a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b))


def _same_model(a, b) -> bool:
    la, lb = jax.tree.leaves((a.params, a.controls)), jax.tree.leaves((b.params, b.controls))
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in builtins.zip(la, lb))


def _stack(trees):
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x, np.float64) for x in xs]), *trees)


def _take(tree, index):
    return jax.tree.map(lambda x: x[index], tree)


# --------------------------------------------------------------------------
# The batched core: one block of members on one device


class BlockResult(eqx.Module):
    """What a block of B members returns (arrays, or numpy once on the host).

    ``observables``: dict name -> (B, time, ...); ``t_end`` (B,) s the time
    each member reached; ``code`` (B,) its solver outcome, an index into
    :data:`STATUS`; ``steps`` (B,) solver steps (the block's, in mode ``"shared"``).
    """

    observables: dict
    t_end: jax.Array
    code: jax.Array
    steps: jax.Array


def _bcast(mask, x):
    return mask.reshape(mask.shape + (1,) * (x.ndim - mask.ndim))


def _member_finite(tree):
    """(B,) whether every entry of each member's slice of ``tree`` is finite."""
    ok = None
    for x in jax.tree.leaves(tree):
        f = jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), axis=1)
        ok = f if ok is None else ok & f
    return ok


def _where_member(mask, a, b):
    return jax.tree.map(lambda x, y: jnp.where(_bcast(mask, x), x, y), a, b)


def _shared_field(t, y, args):
    """Rates of every member; a frozen member (``t_dead`` finite) has zero rates."""
    systems, _ = args
    state, t_dead = y
    rates = jax.vmap(vector_field, in_axes=(None, 0, 0))(t, state, systems)
    alive = ~jnp.isfinite(t_dead)
    rates = jax.tree.map(lambda r: jnp.where(_bcast(alive, r), r, 0.0), rates)
    return rates, jnp.zeros_like(t_dead)


def _shared_norm(scaled_error):
    """Max over members of each member's RMS scaled error (NaN counts as infinite)."""
    state, _ = scaled_error
    leaves = jax.tree.leaves(state)
    sq = sum(jnp.sum(x.reshape(x.shape[0], -1) ** 2, axis=1) for x in leaves)
    rms = jnp.sqrt(sq / sum(x[0].size for x in leaves))
    return jnp.max(jnp.where(jnp.isnan(rms), jnp.inf, rms))


def _zero_nonfinite(x):
    if eqx.is_inexact_array(x):
        return jnp.where(jnp.isfinite(x), x, jnp.zeros_like(x))
    return x


def freeze_or_project(t0, t1, y0, y1, y_error, args, solver_state):
    """After-step hook of a ``"shared"`` block ``((B,) State, t_dead (B,))``: project, or freeze a failing member.

    Every member is projected onto its hub constraints. A live member whose
    new state or error is non-finite makes the step fail (infinite error:
    the step is retried smaller) unless the step is already below ``floor``
    (``args[1]``), in which case that member is frozen at its last state and
    its ``t_dead`` set; a frozen member's error is zero, so it never holds
    the others back.
    """
    systems, floor = args
    state0, dead0 = y0
    state1 = jax.vmap(project, in_axes=(0, 0, None))(y1[0], systems, t1)
    alive = ~jnp.isfinite(dead0)
    ok = _member_finite(state1) & _member_finite(y_error[0])
    keep = alive & ok
    retry = alive & ~ok & ((t1 - t0) > floor)
    kill = alive & ~ok & ~retry
    state1 = _where_member(keep, state1, state0)
    error = jax.tree.map(
        lambda e: jnp.where(_bcast(keep, e), e, jnp.where(_bcast(retry, e), jnp.inf, 0.0)), y_error[0]
    )
    dead1 = jnp.where(kill, t0, dead0)
    solver_state = jax.tree.map(_zero_nonfinite, solver_state)
    return (state1, dead1), (error, jnp.zeros_like(dead0)), solver_state


def _shared_factor(t, y, args, shift):
    """The Rosenbrock-W step matrix of every member of a ``"shared"`` block."""
    return jax.vmap(stiffness.factor, in_axes=(None, 0, 0, None))(t, y[0], args[0], shift)


def _shared_solve(factors, r, args):
    """Every member's stage solve; ``t_dead`` has no rate (``u = r / shift``)."""
    return jax.vmap(stiffness.solve)(factors, r[0], args[0]), r[1] / factors.shift[0]


_SHARED_W = rosenbrock.Linearisation(_shared_factor, _shared_solve)


def _observe_block(t, y, args):
    """Every member's observables of its dense-output state projected at ``t`` (as a single run's)."""
    return jax.vmap(lambda state, system: observe(t, project(state, system, t), system))(y[0], args[0])


def _block_shared(structure, options, params, controls, ts, state0):
    # Assembly runs member by member (lax.map): vmapped, the mass-matrix
    # factorisation becomes XLA's batched triangular solve, ~10x slower per
    # member on a CPU than the unbatched one.
    systems = jax.lax.map(lambda p: assemble(structure, p), params)
    size = jax.tree.leaves(params)[0].shape[0]
    shared = jax.tree.map(lambda x: x[0], controls)  # the members share duration, dt0 and tolerances
    duration = shared.duration
    sol = integrate(
        _shared_field, (state0, jnp.full((size,), jnp.inf)), (systems, _KILL_FLOOR * duration),
        0.0, duration, ts, _observe_block, options=options, controls=shared,
        jumps=jump_times(structure, params) if options.adaptive else None,
        after=freeze_or_project, norm=_shared_norm, stop_on_nonfinite=False, linearisation=_SHARED_W,
    )
    obs = {k: jnp.moveaxis(v, 0, 1) for k, v in sol.observables.items()}
    t_dead = sol.final[1]
    killed = jnp.isfinite(t_dead)
    t_end = jnp.where(killed, t_dead, sol.t_end)
    code = jnp.where(killed, _NONFINITE, outcome(sol.result))
    steps = jnp.broadcast_to(sol.stats["num_steps"], (size,))
    return BlockResult(obs, t_end, code, steps)


def _block_independent(structure, options, params, controls, ts, state0):
    def member(p, c, y0):
        return solve(Model(structure=structure, options=options, params=p, controls=c, ts=ts), y0)

    sol = jax.vmap(member)(params, controls, state0)
    return BlockResult(sol.observables, sol.t_end, outcome(sol.result), sol.stats["num_steps"])


def _block(structure, options, mode, params, controls, ts, state0):
    if mode == "shared":
        return _block_shared(structure, options, params, controls, ts, state0)
    return _block_independent(structure, options, params, controls, ts, state0)


@functools.partial(jax.jit, static_argnums=(0, 1))
def block_starts(structure, options, params, controls):
    """Every member's initial :class:`~esail_jax.dynamics.State` (leaves ``(B, 3, n)``), as a single run's.

    Member by member (``lax.map``), in a program of its own, so that a
    block's equilibrium starts (root finds with lineax's linear solves) run
    outside ``shard_map``, where lineax refuses vectors whose abstract
    sharding differs from its operator's, and so that one device and
    several start every block alike.
    """
    ts = jnp.zeros(1)
    return jax.lax.map(lambda pc: start(Model(structure=structure, options=options, params=pc[0],
                                              controls=pc[1], ts=ts)), (params, controls))


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def solve_block(structure, options, mode, params, controls, ts, state0):
    """Integrate one block of members on one device from ``state0`` (:func:`block_starts`).

    ``params`` and ``controls`` are stacked (every leaf ``(B,)``), ``ts`` the
    saved times. Returns a :class:`BlockResult`.
    One compile per (structure, options, mode, B).
    """
    return _block(structure, options, mode, params, controls, ts, state0)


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
        functools.partial(_block, structure, options, mode),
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
        block = jax.device_put((_take(params, sl), _take(controls, sl)), device)
        parts.append(block_starts(structure, options, *block))
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *parts)


def _run_group(structure, options, mode, params, controls, ts, devices):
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
    for start in range(0, blocks, len(devices)):
        group = devices[: min(len(devices), blocks - start)]
        lo, hi = start * chunk_size, (start + len(group)) * chunk_size
        sl = slice(lo, hi)
        pieces.append(_run_group(structure, options, mode, _take(params, sl), _take(controls, sl), ts, group))
    return jax.tree.map(lambda *xs: np.concatenate(xs), *pieces)


def _worker_chunk(payload):
    """Cluster task: rebuild the stacked inputs and run them on the worker's devices."""
    structure, options, mode, params, controls, ts, chunk_size = payload
    params = Params(**params)
    controls = Controls(**{k: jnp.asarray(v) for k, v in controls.items()})
    return run_chunk(structure, options, mode, params, controls, ts, chunk_size)


# --------------------------------------------------------------------------
# Sizing


def _obs_floats(structure) -> int:
    size = {"axis": 3, "axis_inertial": 3, "tether": structure.count, "aux": structure.aux_count, "residual": 2}
    return sum(math.prod(size[d] for d in dims) for dims in DIMS.values())


def member_bytes(structure, n_times: int) -> int:
    """Estimated device memory of one member (bytes): saved observables, solver stages, mass matrices."""
    state = 2 * 3 * structure.n_points
    return 8 * (2 * n_times * _obs_floats(structure) + 40 * state + 4 * structure.n_points**2)


def _chunk_size(plan, chunk_size, memory_budget, n_devices) -> int:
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


def _pad(plan, chunk_size, multiple):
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
    return _take(plan.params, index), _take(plan.controls, index), len(index)


# --------------------------------------------------------------------------
# Public entry point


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
    start = time.perf_counter()
    signal_name = None
    if cluster is not None:
        out, chunk, n_dev = _run_cluster(plan, cluster, chunk_size, memory_budget, progress)
    else:
        devices = tuple(jax.local_devices() if devices is None else devices)
        if not devices:
            raise ConfigError("sweep: no devices given")
        chunk = _chunk_size(plan, chunk_size, memory_budget, len(devices))
        if handle_signals:
            plan = dataclasses.replace(plan, options=dataclasses.replace(plan.options, interruptible=True))
        with signals_caught(handle_signals):
            out, n_dev = _run_local(plan, chunk, devices, progress), len(devices)
            signal_name = (Watch.signal or "a signal") if Watch.stop.is_set() else None
    wall = time.perf_counter() - start
    ds = _dataset(plan, out, chunk, n_dev, wall)
    if signal_name is not None and "interrupted" in ds["status"].values:
        ds.attrs["interrupted_by"] = signal_name
    return ds


def _bar(total, progress, unit):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, unit=unit, desc="sweep")


def _run_local(plan, chunk, devices, progress):
    params, controls, n = _pad(plan, chunk, 1)
    ts = jnp.asarray(plan.ts)
    blocks = n // chunk
    bar = _bar(blocks, progress, "block")
    pieces = []
    for start in range(0, blocks, len(devices)):
        group = devices[: min(len(devices), blocks - start)]
        sl = slice(start * chunk, (start + len(group)) * chunk)
        pieces.append(_run_group(plan.structure, plan.options, plan.mode, _take(params, sl), _take(controls, sl), ts, group))
        if bar is not None:
            bar.update(len(group))
        if stop_requested():  # only ever set while signals_caught is active
            pieces.append(_not_started(pieces[0], n - sl.stop))
            break
    if bar is not None:
        bar.close()
    return jax.tree.map(lambda *xs: np.concatenate(xs)[: plan.size], *pieces)


def _not_started(like: BlockResult, count: int) -> BlockResult:
    """``count`` members a stop request kept from starting: ``interrupted`` at t = 0, nothing saved."""
    return BlockResult(
        {k: np.full((count,) + v.shape[1:], np.nan) for k, v in like.observables.items()},
        np.zeros(count), np.full(count, STATUS.index("interrupted")), np.zeros(count, np.int64),
    )


def _client(cluster):
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - depends on the optional extra
        raise ConfigError("sweep cluster: needs Dask distributed (pip install 'esail_jax[cluster]')") from None
    if isinstance(cluster, Client):
        return cluster, False
    if isinstance(cluster, str):
        try:
            return Client(cluster, timeout="30s"), True
        except (OSError, TimeoutError) as err:
            raise ConfigError(f"sweep cluster {cluster!r}: cannot connect to the Dask scheduler ({err})") from None
    raise ConfigError(f"sweep cluster = {cluster!r}: expected a distributed.Client or a scheduler address")


def _run_cluster(plan, cluster, chunk_size, memory_budget, progress):
    client, owned = _client(cluster)
    try:
        counts = client.run(_local_device_count)
        if not counts:
            raise ConfigError("sweep cluster: the Dask cluster has no workers")
        per_worker = min(counts.values())
        chunk = _chunk_size(plan, chunk_size, memory_budget, per_worker * len(counts))
        params, controls, n = _pad(plan, chunk, per_worker)
        members = chunk * per_worker
        names = [f.name for f in dataclasses.fields(Params)]
        futures = []
        for lo in range(0, n, members):
            sl = slice(lo, lo + members)
            p, c = _take(params, sl), _take(controls, sl)
            payload = (plan.structure, plan.options, plan.mode,
                       {k: np.asarray(getattr(p, k)) for k in names},
                       {k: np.asarray(getattr(c, k)) for k in ("duration", "dt0", "rtol", "atol", "start")},
                       plan.ts, chunk)
            futures.append(client.submit(_worker_chunk, payload, pure=False))
        bar = _bar(len(futures), progress, "task")
        from distributed import as_completed

        for _ in as_completed(futures):
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        pieces = client.gather(futures)
        out = jax.tree.map(lambda *xs: np.concatenate(xs)[: plan.size], *pieces)
        return out, chunk, per_worker * len(counts)
    finally:
        if owned:
            client.close()


def _local_device_count():
    return len(jax.local_devices())


# --------------------------------------------------------------------------
# Results


def _coordinate(key, values):
    kind = config_mod.SCHEMA[key.split(".")[0]][key.split(".")[1]].kind
    if kind is bool:
        return np.asarray(values, np.int8), {"long_name": f"{key} (1 = true)"}
    if kind is str:
        return np.asarray(values, object), {"long_name": key}
    data = np.asarray([np.nan if v is None else v for v in values], np.float64 if kind is float else np.int64)
    units = config_mod.SCHEMA[key.split(".")[0]][key.split(".")[1]].units
    return data, {"long_name": key, "units": units}


def _dataset(plan, out, chunk, n_devices, wall):
    import xarray as xr

    from .results import _version

    obs, t_end, codes, steps = out.observables, out.t_end, out.code, out.steps
    ts = plan.ts
    duration = float(plan.controls.duration[0])
    n = plan.size
    status, message = [], []
    data = {}
    masked = {k: np.array(v, np.float64) for k, v in obs.items()}
    for i in range(n):
        te = float(t_end[i])
        reached = int(np.sum(ts <= te * (1 + 1e-12) + 1e-12))
        mine = {k: v[i, :reached] for k, v in masked.items()}
        kept, st, msg = settle(ts[:reached], mine, STATUS[int(codes[i])], te, duration, FailureMonitor(plan.configs[i]))
        for v in masked.values():
            v[i, kept:] = np.nan
        status.append(st)
        message.append(msg)
    for name, value in masked.items():
        data[name] = (("sweep", "time") + DIMS[name], value,
                      {"units": UNITS[name], "long_name": DESCRIPTIONS[name]})
    data["status"] = ("sweep", np.asarray(status, object), {"units": "1", "long_name": f"member status ({', '.join(STATUS)})"})
    data["message"] = ("sweep", np.asarray(message, object), {"units": "1", "long_name": "what happened to the member"})
    data["t_end"] = ("sweep", np.asarray(t_end, np.float64), {"units": "s", "long_name": "time the member reached"})
    data["num_steps"] = ("sweep", np.asarray(steps, np.int64),
                         {"units": "1", "long_name": "solver steps (of the member's block in mode 'shared')"})
    s = plan.structure
    coords = {
        "sweep": ("sweep", np.arange(n), {"long_name": "sweep member index"}),
        "time": ("time", ts, {"units": "s", "long_name": "time since start"}),
        "tether": ("tether", np.arange(s.count), {"units": "1", "long_name": "main tether index"}),
        "aux": ("aux", np.arange(s.aux_count), {"units": "1", "long_name": "auxiliary tether index (RU i to RU i+1)"}),
        "axis": ("axis", ["x", "y", "z"], {"long_name": "body axis (Xb, Yb, Zb)"}),
        "axis_inertial": ("axis_inertial", ["x", "y", "z"], {"long_name": "heliocentric ecliptic axis"}),
        "residual": ("residual", ["position", "velocity"], {"long_name": "constraint level"}),
    }
    for k, key in enumerate(plan.keys):
        values, attrs = _coordinate(key, [row[k] for row in plan.values])
        coords[key] = ("sweep", values, attrs)
    attrs = {
        "title": "esail_jax sweep",
        "config": plan.base.to_toml(),
        "esail_jax_version": _version(),
        "vary": json.dumps({k: [row[i] for row in plan.values] for i, k in enumerate(plan.keys)}),
        "zip": int(plan.zip),
        "mode": plan.mode,
        "method": plan.options.method,
        "method_reason": config_mod.solver_choice(plan.base).reason,
        "chunk_size": int(chunk),
        "devices": int(n_devices),
        "members": int(n),
        "members_ok": int(sum(st == "ok" for st in status)),
        "wall_time": float(wall),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


make_callable(__name__)  # es.sweep(...) calls sweep() above
