"""Sweep blocks on a Dask cluster: each group of blocks a task, run on the worker's own devices."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..._model.system import Params
from ..._runtime.progress import count_bar
from ..._solvers.integrate import Controls
from ...config import ConfigError
from .devices import block_size, pad_to_blocks, run_chunk
from .plan import take

__all__ = ["run_cluster", "worker_chunk"]


def worker_chunk(payload):
    """Cluster task: rebuild the stacked inputs and run them on the worker's devices."""
    structure, options, mode, params, controls, ts, chunk_size = payload
    params = Params(**params)
    controls = Controls(**{k: jnp.asarray(v) for k, v in controls.items()})
    return run_chunk(structure, options, mode, params, controls, ts, chunk_size)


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


def run_cluster(plan, cluster, chunk_size, memory_budget, progress):
    client, owned = _client(cluster)
    try:
        counts = client.run(_local_device_count)
        if not counts:
            raise ConfigError("sweep cluster: the Dask cluster has no workers")
        per_worker = min(counts.values())
        chunk = block_size(plan, chunk_size, memory_budget, per_worker * len(counts))
        params, controls, n = pad_to_blocks(plan, chunk, per_worker)
        members = chunk * per_worker
        names = [f.name for f in dataclasses.fields(Params)]
        futures = []
        for lo in range(0, n, members):
            sl = slice(lo, lo + members)
            p, c = take(params, sl), take(controls, sl)
            payload = (plan.structure, plan.options, plan.mode,
                       {k: np.asarray(getattr(p, k)) for k in names},
                       {k: np.asarray(getattr(c, k)) for k in ("duration", "dt0", "rtol", "atol", "start")},
                       plan.ts, chunk)
            futures.append(client.submit(worker_chunk, payload, pure=False))
        bar = count_bar(len(futures), progress, "task")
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
