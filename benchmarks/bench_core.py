"""Core benchmark: the paper's case with every time integration method, and the cost per step against size.

Prints a table and writes it to ``results/bench_core.txt`` (or ``--out``).
First the paper's case (12 + 12 tethers, Table 1, alpha = 30 deg, Type II,
thrust on) over ``--duration`` s from ``--start``, one row per method and
tolerance (``--methods``), side by side in one run: compile time, wall
time, accepted and rejected steps, ms per step, simulated seconds per wall
second, peak memory (RSS), and the accuracy against a Dopri8 reference at
``--reference-rtol`` (the accuracy contract of docs/performance.md): the
largest error of each saved series (spin rates, mean coning, nutation,
tensions, thrust) over the first 600 s as a fraction of its swing there,
and, for longer runs, the relative error of each series' mean. Then
the cost of one right-hand side and of one Rosenbrock-W step matrix (factor
and four stage solves); then the cost of one fixed Dopri8 step against
elements per main tether (5-40) and tether count (4, 12, 24), each the
median of ``--repeats`` runs after compilation.

    python benchmarks/bench_core.py                                  # 15 h paper case (long on 2 cores)
    python benchmarks/bench_core.py --duration 300 --start equilibrium
    python benchmarks/bench_core.py --duration 600 --start equilibrium --methods rk4@0.15,ros34pw3@0.25  # fixed steps
"""

import argparse
import os
import platform
import resource
import statistics
import time

import jax
import numpy as np

import esail_jax as es
from esail_jax._model import initial, stiffness
from esail_jax._solvers import integrate
from esail_jax._model.dynamics import vector_field
from esail_jax._model.model import model_from_config
from esail_jax._drivers.simulate import solve, start
from esail_jax._model.system import assemble

from _table import write_table

SERIES = ("spin_rate", "hub_spin_rate", "coning_angle_mean", "nutation_angle", "tension_main", "thrust_b")


def paper_case(duration, elements, **extra):
    return es.default_config().replace(**{
        "attitude.sail_angle_deg": 30.0,
        "attitude.configuration": "II",
        "main_tether.elements": elements,
        "output.duration": duration,
        "output.save_interval": min(10.0, duration),
        "output.progress": False,
        **extra,
    })


def solver_setting(item):
    """``(method, label, [solver] keys)`` of a ``--methods`` item: ``method:rtol`` (adaptive, atol = rtol)
    or ``method@h`` (fixed steps of ``h`` s)."""
    if "@" in item:
        method, h = item.split("@")
        return method, f"h={h}", {"solver.method": method, "solver.adaptive": False, "solver.dt0": float(h)}
    method, rtol = item.split(":")
    return method, f"{float(rtol):.0e}", {"solver.method": method, "solver.rtol": float(rtol), "solver.atol": float(rtol)}


def timed_solve(cfg):
    """(compile s, run s, Solution) for one config."""
    model = model_from_config(cfg)
    t0 = time.perf_counter()
    compiled = solve.lower(model).compile()
    t1 = time.perf_counter()
    sol = jax.block_until_ready(compiled(model))
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, sol


def errors(obs, ref, times=None, window=None):
    """Largest error of each series as a fraction of the reference's swing, over ``t <= window`` s if given."""
    keep = slice(None) if window is None else np.asarray(times) <= window
    out = {}
    for name in SERIES:
        a, b = np.asarray(obs[name])[keep], np.asarray(ref[name])[keep]
        out[name] = float(np.abs(a - b).max() / max(np.ptp(b, axis=0).max(), 1e-300))
    return out


def mean_errors(obs, ref):
    """Relative error of each series' mean over the run (the largest over its columns)."""
    out = {}
    for name in SERIES:
        a, b = np.asarray(obs[name]).mean(axis=0), np.asarray(ref[name]).mean(axis=0)
        out[name] = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))
    return out


def kernel_costs(cfg, repeats, n=200):
    """(us per right-hand side, us per W factor + 4 stage solves), medians, from loops of ``n`` inside one jit."""
    model = model_from_config(cfg)
    system = assemble(model.structure, model.params)
    y0 = initial.start(system, cfg.initial.state)

    @jax.jit
    def rhs_loop(y):
        def body(_, y):
            r = vector_field(0.0, y, system)
            return jax.tree.map(lambda a, b: a + 1e-30 * b, y, r)
        return jax.lax.fori_loop(0, n, body, y)

    @jax.jit
    def w_loop(y):
        def body(_, y):
            f = stiffness.factor(0.0, y, system, 2.0)
            u = y
            for _ in range(4):
                u = stiffness.solve(f, u, system)
            return jax.tree.map(lambda a, b: a + 1e-30 * b, y, u)
        return jax.lax.fori_loop(0, n, body, y)

    out = []
    for fn in (rhs_loop, w_loop):
        jax.block_until_ready(fn(y0))
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(y0))
            times.append(time.perf_counter() - t0)
        out.append(statistics.median(times) / n * 1e6)
    return out


def step_cost(count, elements, steps, repeats):
    """Median wall time per fixed step (s) of a Dopri8 fixed-step run of ``steps`` steps (its start excluded)."""
    cfg = es.default_config().replace(**{
        "main_tether.count": count, "main_tether.elements": elements,
        "aux_tether.enabled": count >= 3, "solver.method": "dopri8", "solver.adaptive": False, "solver.dt0": 0.01,
        "output.duration": 0.01 * steps, "output.save_interval": 0.01 * steps, "output.progress": False,
    })
    model = model_from_config(cfg)
    y0 = start(model)  # the spinning equilibrium's root find, outside the timing
    compiled = solve.lower(model, y0).compile()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(model, y0))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / steps


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=54000.0, help="simulated seconds of the paper case")
    ap.add_argument("--elements", type=int, default=10, help="main-tether elements of the paper case")
    ap.add_argument("--start", default="unstretched", choices=("unstretched", "equilibrium"))
    ap.add_argument("--methods", default="rk4:1e-8,rk4:1e-7,dopri8:1e-8,bosh3:1e-8,tsit5:1e-8,ros34pw2:1e-7,ros34pw2:3e-8",
                    help="comma-separated method:rtol (adaptive, atol = rtol) or method@h (fixed steps of h s)")
    ap.add_argument("--reference-rtol", type=float, default=1e-10, help="Dopri8 reference (0: no accuracy columns)")
    ap.add_argument("--steps", type=int, default=200, help="fixed steps per cost-per-step sample")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="results/bench_core.txt")
    args = ap.parse_args()

    lines = [f"# esail_jax core benchmark on {platform.processor() or platform.machine()}, "
             f"{os.cpu_count()} cores, JAX {jax.__version__} ({jax.devices()[0].platform})"]
    lines += [
        f"## paper case: 12 main + 12 aux tethers, {args.elements} elements, alpha 30 deg, Type II, thrust on, "
        f"{args.start} start, {args.duration:g} s",
        f"{'method':>9} {'rtol, h':>7} {'compile s':>9} {'wall s':>8} {'steps':>8} {'rejected':>8} {'ms/step':>8} "
        f"{'sim s/wall s':>12} {'RSS MiB':>8}  max error / swing over 600 s; relative error of the run's means "
        f"({', '.join(SERIES)})",
    ]
    ref = None
    if args.reference_rtol > 0:
        cfg = paper_case(args.duration, args.elements, **{"initial.state": args.start, "solver.method": "dopri8",
                                                          "solver.rtol": args.reference_rtol,
                                                          "solver.atol": args.reference_rtol})
        _, ref_s, sol = timed_solve(cfg)
        ref = sol.observables
        saved = integrate.save_times(args.duration, min(10.0, args.duration))
        lines.append(f"reference: dopri8 at rtol {args.reference_rtol:g}: {ref_s:.1f} s, {int(sol.stats['num_steps'])} steps")
        print(lines[-1], flush=True)
    for item in args.methods.split(","):
        method, setting, keys = solver_setting(item)
        cfg = paper_case(args.duration, args.elements, **{"initial.state": args.start, **keys})
        compile_s, run_s, sol = timed_solve(cfg)
        steps, rejected = int(sol.stats["num_steps"]), int(sol.stats["num_rejected_steps"])
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        acc = "-"
        if ref is not None:
            acc = " ".join(f"{e:.1e}" for e in errors(sol.observables, ref, saved, 600.0).values())
            if args.duration > 600.0:
                acc += "; means: " + " ".join(f"{e:.1e}" for e in mean_errors(sol.observables, ref).values())
        lines.append(f"{method:>9} {setting:>7} {compile_s:>9.1f} {run_s:>8.1f} {steps:>8d} {rejected:>8d} "
                     f"{run_s / steps * 1e3:>8.2f} {args.duration / run_s:>12.1f} {peak:>8.0f}  {acc}")
        print(lines[-1], flush=True)
    rhs_us, w_us = kernel_costs(paper_case(args.duration, args.elements, **{"initial.state": args.start}), args.repeats)
    lines += ["", f"one right-hand side: {rhs_us:.1f} us; one W factor + 4 stage solves: {w_us:.1f} us (medians)"]
    lines += [
        "",
        "## cost per fixed Dopri8 step (median of repeats)",
        f"{'tethers':>8} {'elements':>8} {'us/step':>9}",
    ]
    print("\n".join(lines[-5:]), flush=True)
    for count, elements in [(12, 5), (12, 10), (12, 20), (12, 40), (4, 10), (24, 10)]:
        cost = step_cost(count, elements, args.steps, args.repeats)
        lines.append(f"{count:>8} {elements:>8} {cost * 1e6:>9.1f}")
        print(lines[-1], flush=True)
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
