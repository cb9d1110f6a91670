"""What starting and watching a run costs: the compile, the compilation cache, the segments.

Three measurements of the same case (default: the paper's, 300 s simulated):

* **compile and cache** -- ``esail_jax._drivers.simulate`` in three fresh processes:
  the cache off, the cache empty (this compiles and writes it) and the
  cache filled by the previous one; each reports the run's
  ``attrs["compile_time"]`` (tracing, lowering and compiling, or loading)
  and the process's wall time;
* **code generation** -- ``--codegen-repeats`` interleaved pairs of fresh processes, the
  cache off, with XLA:CPU's defaults (``ESAIL_JAX_CODEGEN=default``) and with
  esail_jax's flags (``compilation.CODEGEN_FLAGS``): the compile time and the
  fastest of three compiled runs of the same case, medians over the pairs;
* **segments** -- in this process, after compile: a run as ``simulate``
  integrates it (segments of at most ``integrate.SEGMENT_STEPS`` steps,
  progress bar and signal handling between them) against one solve of the
  whole span, interleaved ``--repeats`` times; medians and their ratio.

Written to ``results/bench_startup.txt`` (or ``--out``).

    python benchmarks/bench_startup.py
    python benchmarks/bench_startup.py --duration 60 --repeats 3 --codegen-repeats 3
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import jax

from _table import write_table

CHILD = """
import json, sys, time
t0 = time.perf_counter()
import esail_jax as es
cfg = es.default_config().replace(**json.loads(sys.argv[1]))
ds = es.simulate(cfg, progress=False)
wall = time.perf_counter() - t0
runs = []
for _ in range(3):
    t1 = time.perf_counter()
    again = es.simulate(cfg, progress=False)
    runs.append(time.perf_counter() - t1)
print(json.dumps({"compile": ds.attrs["compile_time"], "wall": wall, "run": min(runs),
                  "steps": ds.attrs["num_steps"], "tension": float(again.tension_main[-1, 0])}))
"""


def fresh_process(changes, cache, codegen=None):
    """Run the case in a new Python process with ``ESAIL_JAX_CACHE=cache`` (and ``ESAIL_JAX_CODEGEN=codegen``):
    its compile time, wall time, the compiled second run's time, steps."""
    env = {**os.environ, "ESAIL_JAX_CACHE": cache}
    if codegen is not None:
        env["ESAIL_JAX_CODEGEN"] = codegen
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(changes)], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds (default 300)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--codegen-repeats", type=int, default=3, help="pairs of fresh processes (0: skip)")
    parser.add_argument("--method", help="solver.method (default: the config's default)")
    parser.add_argument("--out", default="results/bench_startup.txt")
    args = parser.parse_args()
    changes = {"output.duration": args.duration, "output.save_interval": 10.0, "output.progress": False}
    if args.method:
        changes["solver.method"] = args.method

    with tempfile.TemporaryDirectory() as cache:
        starts = [("cache off", fresh_process(changes, "off")),
                  ("cache empty", fresh_process(changes, cache)),
                  ("cache filled", fresh_process(changes, cache))]
    codegen = {"XLA defaults": [], "esail_jax flags": []}
    for _ in range(args.codegen_repeats):
        codegen["XLA defaults"].append(fresh_process(changes, "off", "default"))
        codegen["esail_jax flags"].append(fresh_process(changes, "off"))

    import esail_jax as es
    from esail_jax._solvers.integrate import SEGMENT_STEPS
    from esail_jax._runtime.compilation import CODEGEN_FLAGS
    from esail_jax._model.model import model_from_config
    from esail_jax._drivers.simulate import simulate, solve, start

    cfg = es.default_config().replace(**changes)
    model = model_from_config(cfg)
    y0 = start(model)
    jax.block_until_ready(solve(model, y0))  # compile both: one solve of the whole span (up to
    simulate(cfg, progress=False, y0=y0)     # solver.max_steps) and the segments' solve
    walls, steps = {"one solve": [], "segments": []}, {}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        sol = jax.block_until_ready(solve(model, y0))
        walls["one solve"].append(time.perf_counter() - t0)
        steps["one solve"] = int(sol.stats["num_steps"])
        t0 = time.perf_counter()
        ds = simulate(cfg, progress=True, handle_signals=True, y0=y0)
        walls["segments"].append(time.perf_counter() - t0)
        steps["segments"] = int(ds.attrs["num_steps"])
    med = {k: statistics.median(v) for k, v in walls.items()}

    lines = [
        f"esail_jax start-up and segments: paper default case, {args.duration:g} s simulated"
        + (f", solver.method = {args.method}" if args.method else ""),
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, JAX {jax.__version__}",
        "",
        "fresh processes, one after another:",
        f"{'start':<14} {'compile s':>10} {'process wall s':>15} {'steps':>8}",
    ]
    for name, r in starts:
        lines.append(f"{name:<14} {r['compile']:>10.1f} {r['wall']:>15.1f} {r['steps']:>8d}")
    if args.codegen_repeats:
        lines += ["", f"code generation, cache off, {args.codegen_repeats} interleaved pairs of fresh processes "
                  f"(medians; flags: {' '.join(CODEGEN_FLAGS)}):",
                  f"{'setting':<16} {'compile s':>10} {'compiled run s':>15} {'steps':>8} {'root tension N':>16}"]
        for name, rs in codegen.items():
            lines.append(f"{name:<16} {statistics.median(r['compile'] for r in rs):>10.1f} "
                         f"{statistics.median(r['run'] for r in rs):>15.2f} {rs[0]['steps']:>8d} "
                         f"{rs[0]['tension']:>16.10f}")
    lines += [
        "",
        f"after compile, {args.repeats} interleaved repeats (segments of at most {SEGMENT_STEPS} steps, "
        "progress bar and signals between them):",
        f"{'variant':<10} {'median run s':>13} {'steps':>8} {'us/step':>9}",
    ]
    for name in ("one solve", "segments"):
        lines.append(f"{name:<10} {med[name]:>13.3f} {steps[name]:>8d} {1e6 * med[name] / steps[name]:>9.1f}")
    lines += ["", f"segments / one solve (medians): {med['segments'] / med['one solve']:.3f}",
              f"all runs (s): one solve {', '.join(f'{w:.3f}' for w in walls['one solve'])}; "
              f"segments {', '.join(f'{w:.3f}' for w in walls['segments'])}"]
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
