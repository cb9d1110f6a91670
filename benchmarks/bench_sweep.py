"""Sweep throughput: members per second against batch size, against one run at a time.

A small sail (4 tethers x 4 elements, 1 km, aux ring, ``--method`` (default
Dopri8), rtol = atol = 1e-8, ``--duration`` s) with the sail angle varied across the batch.
For batch sizes 1, 8, 64, 256 (``--batches``) it measures, on one device:
compile time of the block solve, run time (median of ``--repeats`` after a
warm-up), members per second, simulated seconds per wall second per member,
and the per-member cost relative to one single run (``es.solve``, the same
config, its own compile and median). ``--cpu-cores N`` splits the CPU into
N devices and runs each batch as N blocks at once (``esail sweep
--cpu-cores``); the single run still uses one core. Mode ``shared`` (default) folds the
batch into the state with one step size; ``--mode independent`` measures
``jax.vmap`` of the single-run solve instead.

Prints a table and writes it to ``results/bench_sweep.txt`` (or ``--out``).

    python benchmarks/bench_sweep.py                          # 60 s runs, batches 1 8 64 256
    python benchmarks/bench_sweep.py --duration 20 --batches 1 8 64
"""

import argparse
import functools
import os
import platform
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

import esail_jax as es
from esail_jax._drivers.sweep import block as sweep_block
from esail_jax._drivers.sweep import devices as sweep_devices
from esail_jax._drivers.sweep import plan as sweep_plan
from esail_jax._model.model import model_from_config
from esail_jax._drivers.simulate import solve


def small_sail(duration, fixed, method="dopri8"):
    return es.default_config().replace(**{
        "solver.method": method,
        "main_tether.count": 4, "main_tether.elements": 4, "main_tether.length": 1000.0,
        "attitude.sail_angle_deg": 30.0, "output.duration": duration,
        "output.save_interval": min(10.0, duration), "output.progress": False,
        "solver.adaptive": not fixed, "solver.dt0": 0.01,
    })


def median_time(fn, repeats):
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def single(cfg, repeats):
    model = model_from_config(cfg)
    t0 = time.perf_counter()
    compiled = solve.lower(model).compile()
    compile_s = time.perf_counter() - t0
    run, sol = median_time(lambda: compiled(model), repeats)
    return compile_s, run, int(sol.stats["num_steps"])


def batch(cfg, size, mode, repeats):
    """One block of ``size`` members on one device, or ``size / devices`` members on each device at once."""
    angles = list(np.linspace(0.0, 45.0, size))
    plan = es.plan_sweep(cfg, {"attitude.sail_angle_deg": angles}, mode=mode)
    ts = jnp.asarray(plan.ts)
    devices = jax.local_devices()
    if len(devices) == 1:
        starts = sweep_block.block_starts(plan.structure, plan.options, plan.params, plan.controls)
        args = (plan.structure, plan.options, mode, plan.params, plan.controls, ts, starts)
        t0 = time.perf_counter()
        compiled = sweep_block.solve_block.lower(*args).compile()
        compile_s = time.perf_counter() - t0
        run, out = median_time(  # the members' starts included, as in a sweep
            lambda: compiled(*args[3:6], sweep_block.block_starts(plan.structure, plan.options, plan.params, plan.controls)),
            repeats)
    else:
        if size % len(devices):
            raise SystemExit(f"batch {size} does not split over {len(devices)} devices")
        fn = functools.partial(sweep_devices.run_chunk, plan.structure, plan.options, mode, plan.params, plan.controls, ts,
                               size // len(devices))
        t0 = time.perf_counter()
        fn()
        first = time.perf_counter() - t0
        run, out = median_time(fn, repeats)
        compile_s = first - run  # the first call's compile (run_chunk compiles on first use)
    codes = np.asarray(out.code)
    return compile_s, run, int(np.max(np.asarray(out.steps))), int(np.sum(codes == 0))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds per member")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64, 256])
    parser.add_argument("--mode", choices=sweep_plan.MODES, default="shared")
    parser.add_argument("--fixed", action="store_true", help="fixed steps of 0.01 s instead of adaptive")
    parser.add_argument("--method", default="dopri8", help="solver.method of every run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cpu-cores", type=int, default=1,
                        help="split the CPU into this many devices; each batch runs as that many blocks at once "
                             "(the single run still uses one)")
    parser.add_argument("--out", default=os.path.join("results", "bench_sweep.txt"))
    args = parser.parse_args()
    if args.cpu_cores > 1:
        es.use_cpu_cores(args.cpu_cores)

    cfg = small_sail(args.duration, args.fixed, args.method)
    device = jax.devices()[0]
    lines = [
        f"esail_jax sweep benchmark: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"device {device.platform}:{device.device_kind}, jax {jax.__version__}",
        f"small sail 4 x 4 elements, 1 km, aux ring, {args.method} {'fixed 0.01 s' if args.fixed else 'adaptive 1e-8'}, "
        f"{args.duration:g} s simulated; mode {args.mode}; medians of {args.repeats}; "
        f"each batch over {len(jax.local_devices())} device(s)",
        "",
    ]
    c1, r1, steps1 = single(cfg, args.repeats)
    header = f"{'batch':>6} {'compile s':>10} {'run s':>9} {'steps':>7} {'ok':>4} {'members/s':>10} {'sim s/wall s/member':>20} {'cost/member vs single':>22}"
    lines += [header, "-" * len(header)]
    lines.append(f"{'single':>6} {c1:10.1f} {r1:9.3f} {steps1:7d} {1:4d} {1 / r1:10.3f} {args.duration / r1:20.2f} {1.0:22.3f}")
    print("\n".join(lines), flush=True)
    for size in args.batches:
        c, r, steps, ok = batch(cfg, size, args.mode, args.repeats)
        row = (f"{size:6d} {c:10.1f} {r:9.3f} {steps:7d} {ok:4d} {size / r:10.3f} "
               f"{args.duration * size / r:20.2f} {(r / size) / r1:22.3f}")
        lines.append(row)
        print(row, flush=True)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
