"""Core benchmark: the paper's full case and the cost per step against size.

Prints a table and writes it to ``results/bench_core.txt`` (or ``--out``).
Rows: compile time, wall time, steps, simulated seconds per wall second,
peak memory (RSS) for the paper's case (12 + 12 tethers, Table 1,
alpha = 30 deg, Type II, thrust on) over ``--duration`` s; then the cost of
one step against elements per main tether (5-40) and tether count (4, 12,
24), each measured as the median of ``--repeats`` runs of a fixed number of
steps after compilation.

    python benchmarks/bench_core.py                 # 15 h paper case (long on 2 cores)
    python benchmarks/bench_core.py --duration 600  # a quick look
"""

import argparse
import os
import platform
import resource
import statistics
import time

import jax

import esail_jax as es
from esail_jax.model import model_from_config
from esail_jax.simulate import solve


FAST = {"main_tether.mass_matrix": "lumped", "aux_tether.mass_matrix": "lumped",
        "solver.rtol": 1e-6, "solver.atol": 1e-6}


def paper_case(duration, elements, **extra):
    return es.default_config().replace(**{
        "attitude.sail_angle_deg": 30.0,
        "attitude.configuration": "II",
        "main_tether.elements": elements,
        "output.duration": duration,
        "output.save_interval": min(60.0, duration),
        "output.progress": False,
        **extra,
    })


def timed_solve(cfg):
    """(compile s, run s, steps, diffrax result) for one config."""
    model = model_from_config(cfg)
    t0 = time.perf_counter()
    compiled = solve.lower(model).compile()
    t1 = time.perf_counter()
    sol = jax.block_until_ready(compiled(model))
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, int(sol.stats["num_steps"]), sol.result


def step_cost(count, elements, steps, repeats):
    """Median wall time per fixed step (s) of a Dopri8 fixed-step run of ``steps`` steps."""
    cfg = es.default_config().replace(**{
        "main_tether.count": count, "main_tether.elements": elements,
        "aux_tether.enabled": count >= 3, "solver.adaptive": False, "solver.dt0": 0.01,
        "output.duration": 0.01 * steps, "output.save_interval": 0.01 * steps, "output.progress": False,
    })
    model = model_from_config(cfg)
    compiled = solve.lower(model).compile()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(model))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / steps


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=54000.0, help="simulated seconds of the paper case")
    ap.add_argument("--elements", type=int, default=10, help="main-tether elements of the paper case")
    ap.add_argument("--steps", type=int, default=200, help="fixed steps per cost-per-step sample")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="results/bench_core.txt")
    args = ap.parse_args()

    lines = [f"# esail_jax core benchmark on {platform.processor() or platform.machine()}, "
             f"{os.cpu_count()} cores, JAX {jax.__version__} ({jax.devices()[0].platform})"]
    lines += [
        "## paper case: 12 main + 12 aux tethers, alpha 30 deg, Type II, thrust on, Dopri8 adaptive",
        f"{'settings':>28} {'elements':>8} {'sim s':>9} {'compile s':>10} {'wall s':>9} {'steps':>9} "
        f"{'sim s/wall s':>13} {'peak RSS MiB':>13}",
    ]
    for name, extra in [("default (consistent, 1e-8)", {}), ("fast (lumped, 1e-6)", FAST)]:
        compile_s, run_s, steps, _ = timed_solve(paper_case(args.duration, args.elements, **extra))
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        lines.append(f"{name:>28} {args.elements:>8} {args.duration:>9.0f} {compile_s:>10.1f} {run_s:>9.1f} "
                     f"{steps:>9d} {args.duration / run_s:>13.2f} {peak:>13.0f}")
        print(lines[-1], flush=True)
    lines += [
        "",
        "## cost per fixed Dopri8 step (median of repeats)",
        f"{'tethers':>8} {'elements':>8} {'us/step':>9}",
    ]
    print("\n".join(lines), flush=True)
    for count, elements in [(12, 5), (12, 10), (12, 20), (12, 40), (4, 10), (24, 10)]:
        cost = step_cost(count, elements, args.steps, args.repeats)
        lines.append(f"{count:>8} {elements:>8} {cost * 1e6:>9.1f}")
        print(lines[-1], flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
