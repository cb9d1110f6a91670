"""Scenario benchmark: the paper's section 3.4-3.5 families as run by the examples.

One row per example configuration (``examples/control_*.toml``, with the
files' discretisation: see their headers), over ``--duration`` simulated
seconds (default 1 h of the files' 10 h): compile time, wall time of the
compiled solve, steps (accepted + rejected), simulated seconds per wall
second and wall time per step. Families:

* hub-only spin-rate control, tethers 10 m, 100 m, 1 km, 10 km (Fig 17);
* hub + remote-unit control, 10 km (Fig 18);
* deployment with control (Fig 19): run when the model has deployment
  (a ``deploy*`` field in :class:`esail_jax.Structure` and an
  ``examples/deploy*.toml``), otherwise reported as not available.

Prints a table and writes it to ``results/bench_scenarios.txt`` (or ``--out``).

    python benchmarks/bench_scenarios.py                  # 1 h of each scenario
    python benchmarks/bench_scenarios.py --duration 36000 # the examples' full 10 h
    python benchmarks/bench_scenarios.py --only control_hub_10m --duration 600
"""

import argparse
import os
import platform
from pathlib import Path

import diffrax
import jax

import esail_jax as es
from bench_core import timed_solve  # same timing (compile s, run s, Solution)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

FAMILIES = [
    ("hub control", "control_hub_10m"),
    ("hub control", "control_hub_100m"),
    ("hub control", "control_hub_1km"),
    ("hub control", "control_hub_10km"),
    ("hub+remote control", "control_hub_remote_10km"),
]


def deployment_cases():
    """``(family, name)`` rows for the deployment examples."""
    return [("deployment + control", p.stem) for p in sorted(EXAMPLES.glob("deploy*.toml"))]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds per scenario")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these example names")
    ap.add_argument("--out", default="results/bench_scenarios.txt")
    args = ap.parse_args()

    rows = FAMILIES + deployment_cases()
    if args.only:
        rows = [r for r in rows if r[1] in args.only]
    lines = [
        f"# esail_jax scenario benchmark on {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, JAX {jax.__version__} ({jax.devices()[0].platform}); "
        f"{args.duration:g} s simulated per scenario, each file's method and tolerances ('auto' where unset)",
        f"{'family':<21} {'scenario':<24} {'elements':>8} {'compile s':>10} {'wall s':>8} {'steps':>8} "
        f"{'sim s/wall s':>13} {'ms/step':>8}",
    ]
    print("\n".join(lines), flush=True)
    for family, name in rows:
        cfg = es.load_config(EXAMPLES / f"{name}.toml").replace(**{
            "output.duration": args.duration,
            "output.save_interval": min(60.0, args.duration),
            "output.progress": False,
        })
        compile_s, run_s, sol = timed_solve(cfg)
        steps, result = int(sol.stats["num_steps"]), sol.result
        elements = f"{cfg.main_tether.elements}+{cfg.aux_tether.elements}"
        note = "" if result == diffrax.RESULTS.successful else f"  ({diffrax.RESULTS[result]})"
        lines.append(
            f"{family:<21} {name:<24} {elements:>8} {compile_s:>10.1f} {run_s:>8.1f} {steps:>8d} "
            f"{args.duration / run_s:>13.1f} {1e3 * run_s / max(steps, 1):>8.3f}{note}"
        )
        print(lines[-1], flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
