"""What watching a run costs: the progress bar and Ctrl-C against a plain solve.

A watched solve (``esail run``: progress bar and SIGINT/SIGTERM handling)
asks the host every ``WATCH_EVERY`` accepted steps. This compiles the same
case plain and watched, then runs each ``--repeats`` times, interleaved, and
prints the median wall times and their ratio; written to
``results/bench_watch.txt`` (or ``--out``).

    python benchmarks/bench_watch.py                    # the paper's default case, 300 s
    python benchmarks/bench_watch.py --duration 60 --repeats 3
"""

import argparse
import dataclasses
import os
import platform
import statistics
import time

import jax

import esail_jax as es
from esail_jax.integrate import WATCH_EVERY
from esail_jax.model import model_from_config
from esail_jax.progress import StepBar
from esail_jax.simulate import solve
from esail_jax.watch import Watch, signals_caught

from _table import write_table


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds (default 300)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default="results/bench_watch.txt")
    args = parser.parse_args()

    cfg = es.default_config().replace(**{"output.duration": args.duration, "output.save_interval": 10.0,
                                         "output.progress": False})
    plain = model_from_config(cfg)
    watched = dataclasses.replace(plain, options=dataclasses.replace(plain.options, progress=True, interruptible=True))
    compiled, compile_s = {}, {}
    for name, model in (("plain", plain), ("watched", watched)):
        t0 = time.perf_counter()
        compiled[name] = solve.lower(model).compile()
        compile_s[name] = time.perf_counter() - t0
    walls, steps = {"plain": [], "watched": []}, {}
    for _ in range(args.repeats):
        for name, model in (("plain", plain), ("watched", watched)):
            bar = StepBar(0.0, args.duration) if name == "watched" else None
            Watch.on_step = None if bar is None else bar.step
            with signals_caught(name == "watched"):
                t0 = time.perf_counter()
                sol = jax.block_until_ready(compiled[name](model))
                walls[name].append(time.perf_counter() - t0)
            Watch.on_step = None
            if bar is not None:
                bar.close(args.duration, int(sol.stats["num_accepted_steps"]))
            steps[name] = int(sol.stats["num_steps"])
    med = {k: statistics.median(v) for k, v in walls.items()}
    lines = [
        f"esail_jax watched-solve cost: paper default case, {args.duration:g} s simulated, "
        f"{args.repeats} interleaved repeats, host report every {WATCH_EVERY} accepted steps",
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, JAX {jax.__version__}",
        "",
        f"{'variant':<10} {'compile s':>10} {'median run s':>13} {'steps':>8} {'us/step':>9}",
    ]
    for name in ("plain", "watched"):
        lines.append(f"{name:<10} {compile_s[name]:>10.1f} {med[name]:>13.3f} {steps[name]:>8d} "
                     f"{1e6 * med[name] / steps[name]:>9.1f}")
    lines += ["", f"watched / plain (medians): {med['watched'] / med['plain']:.3f}",
              f"all runs (s): plain {', '.join(f'{w:.3f}' for w in walls['plain'])}; "
              f"watched {', '.join(f'{w:.3f}' for w in walls['watched'])}"]
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
