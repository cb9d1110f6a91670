"""Adjoint benchmark: reverse (checkpointed) and forward mode against the forward solve.

For a reduced sail (default 12 tethers x 3 elements, aux ring of 2-element
tethers, 10 km, Table 1, sail angle 30 deg, hub + remote control with smooth
saturation, smooth tension, equilibrium start, Dopri8 at rtol = atol = 1e-8)
and horizons of 10 min, 1 h and 5 h, measures:

* ``forward``: the plain solve (``adjoint="checkpoint"``, primal only);
* ``reverse``: value and gradient of a scalar objective (the spin-rate
  tracking objective of :mod:`esail_jax._drivers.tune`) with respect to ALL the
  continuous parameters of the issue (14) -- one backward pass;
* ``fwd-mode``: ``jax.jacfwd`` (diffrax ``ForwardMode``) of the same
  objective with respect to ``--forward-params`` parameters (default 2,
  the control gains: forward mode is for few parameters).

Checkpoints: diffrax's ``RecursiveCheckpointAdjoint(checkpoints=None)``
allocates ``c = floor(sqrt(2 max_steps))`` checkpoints up front (online
binomial scheme, Stumm & Walther 2010); runs of at most ``c`` steps store
every step and recompute nothing, longer ones recompute. ``--max-steps``
(default 1e7 -> c = 4471) therefore fixes the memory of the reverse pass,
independent of the horizon.

Every horizon shares one compilation per mode (the saved-time grid has a
fixed length, the duration is traced). Each mode runs in its own subprocess
so that its peak resident memory (``ru_maxrss``) is its own; the peak is
read after each horizon (in increasing order), so growth with the horizon
shows as growth down the column (the first horizon's call includes the
compilation, reported as ``1st call``). Ratios to the forward solve are
given in CPU time (``time.process_time``, robust to other load on a shared
machine) and in wall time.

    python benchmarks/bench_gradients.py                    # 10 min, 1 h, 5 h
    python benchmarks/bench_gradients.py --horizons 600,3600 --elements 2

Prints a table and writes ``results/bench_gradients.txt`` (or ``--out``).
"""

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

from _table import write_table

WRT = (
    "control.gain_hub", "control.gain_remote", "control.desired_spin_rate", "attitude.spin_plane_offset",
    "attitude.sail_angle_deg", "main_tether.length", "main_tether.youngs_modulus",
    "aux_tether.youngs_modulus", "main_tether.linear_density", "aux_tether.linear_density",
    "remote_unit.mass", "main_tether.voltage", "environment.thrust_coefficient", "hub.spin_rate",
)


def config(args):
    import esail_jax as es

    return es.default_config().replace(**{
        "main_tether.count": args.count, "main_tether.elements": args.elements,
        "aux_tether.elements": args.aux_elements, "attitude.sail_angle_deg": 30.0,
        "control.mode": "hub+remote", "control.gain_hub": 10.0, "control.gain_remote": 10.0,
        "control.saturation": "smooth", "solver.tension_model": "smooth",
        "initial.state": "equilibrium", "solver.method": "dopri8", "solver.max_steps": args.max_steps,
        "output.duration": 600.0, "output.save_interval": 60.0, "output.progress": False,
    })


def child(args):
    """Run one mode over all horizons; print one JSON line per horizon."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from esail_jax._drivers.gradients import observables_fn
    from esail_jax._drivers.tune import spin_rate_tracking

    cfg = config(args)
    mode = args.child
    adjoint = "forward" if mode == "fwd-mode" else "checkpoint"
    wrt = WRT[: args.forward_params] if mode == "fwd-mode" else WRT
    grid = np.linspace(0.0, 1.0, args.saves)
    f = observables_fn(cfg, ts=grid * 600.0, wrt=wrt, adjoint=adjoint, duration=600.0)

    def objective(f, values):
        obs = f(values)
        return spin_rate_tracking(obs, f.ts, f.params_for(values))

    def stats_of(f, values):
        return f.solve(values).stats["num_steps"]

    run = {
        "forward": eqx.filter_jit(lambda f, v: (objective(f, v), 0)),
        "reverse": eqx.filter_jit(lambda f, v: (jax.value_and_grad(objective, argnums=1)(f, v), 0)),
        "fwd-mode": eqx.filter_jit(lambda f, v: (jax.jacfwd(objective, argnums=1)(f, v), 0)),
    }[mode]
    steps_fn = eqx.filter_jit(stats_of)
    for horizon in args.horizons:
        g = eqx.tree_at(lambda m: (m.ts, m.controls.duration), f,
                        (jnp.asarray(grid * horizon), jnp.asarray(float(horizon))))
        v = g.values0
        t1 = time.perf_counter()
        out = jax.block_until_ready(run(g, v))  # the first horizon compiles here
        t2 = time.perf_counter()
        c2 = time.process_time()
        out = jax.block_until_ready(run(g, v))
        t3 = time.perf_counter()
        c3 = time.process_time()
        steps = int(jax.block_until_ready(steps_fn(g, v))) if mode == "forward" else None
        leaves = jax.tree.leaves(out)
        finite = bool(all(np.all(np.isfinite(np.asarray(x))) for x in leaves))
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MiB (Linux: KiB)
        print(json.dumps({
            "mode": mode, "horizon": horizon, "first": t2 - t1, "run": t3 - t2, "cpu": c3 - c2,
            "steps": steps, "rss_mib": rss,
            "finite": finite, "n_params": len(wrt),
        }), flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--horizons", default="600,3600,18000", help="comma-separated horizons (s)")
    parser.add_argument("--count", type=int, default=12)
    parser.add_argument("--elements", type=int, default=3)
    parser.add_argument("--aux-elements", type=int, default=2)
    parser.add_argument("--saves", type=int, default=61, help="saved times per run (fixed: one compile)")
    parser.add_argument("--max-steps", type=int, default=10_000_000)
    parser.add_argument("--forward-params", type=int, default=2)
    parser.add_argument("--modes", default="forward,reverse,fwd-mode")
    parser.add_argument("--out", default="results/bench_gradients.txt")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    args.horizons = [float(h) for h in args.horizons.split(",")]
    if args.child:
        child(args)
        return

    rows = []
    for mode in args.modes.split(","):
        cmd = [sys.executable, __file__, "--child", mode, "--horizons", ",".join(map(str, args.horizons)),
               "--count", str(args.count), "--elements", str(args.elements),
               "--aux-elements", str(args.aux_elements), "--saves", str(args.saves),
               "--max-steps", str(args.max_steps), "--forward-params", str(args.forward_params)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        got = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
        if proc.returncode != 0 and not got:
            print(proc.stderr[-3000:], file=sys.stderr)
        rows.extend(got)

    fwd = {r["horizon"]: r for r in rows if r["mode"] == "forward"}
    checkpoints = int(((2 * args.max_steps + 0.25) ** 0.5) - 1.5) + 1
    lines = [
        f"bench_gradients: {args.count} tethers x {args.elements} elements, aux {args.aux_elements}, "
        f"Dopri8 rtol=atol=1e-8, smooth tension/saturation, equilibrium start, hub+remote control",
        f"machine: {platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"max_steps = {args.max_steps} -> {checkpoints} checkpoints; {args.saves} saved times",
        f"reverse: value+grad w.r.t. {len(WRT)} parameters; fwd-mode: jacfwd w.r.t. {args.forward_params}",
        "",
        f"{'mode':9s} {'horizon':>8s} {'steps':>7s} {'1st call s':>10s} {'wall s':>8s} {'cpu s':>8s} "
        f"{'x fwd(cpu)':>10s} {'x fwd(wall)':>11s} {'peak RSS MiB':>12s} finite",
    ]
    for r in rows:
        base = fwd.get(r["horizon"])
        ratio = r["run"] / base["run"] if base else float("nan")
        ratio_cpu = r["cpu"] / base["cpu"] if base else float("nan")
        steps = base["steps"] if base else None
        lines.append(
            f"{r['mode']:9s} {r['horizon'] / 3600:7.2f}h {steps if steps is not None else '-':>7} "
            f"{r['first']:10.1f} {r['run']:8.2f} {r['cpu']:8.2f} {ratio_cpu:10.2f} {ratio:11.2f} "
            f"{r['rss_mib']:12.0f} {r['finite']}"
        )
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
