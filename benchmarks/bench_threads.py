"""XLA:CPU's thread pool for single runs: ``esail run`` with one thread (its default) against XLA's own.

``esail run`` and ``esail resume`` set ``NPROC=1`` before JAX starts (``esail_jax._runtime.threads``),
so XLA:CPU runs a single run's program on one intra-op thread; XLA's own choice is one per core.
Each case is run as a whole ``esail run CONFIG -o OUT.nc`` process with the compilation cache
filled (a warm-up run of each setting first; each setting has a cache directory of its own,
``esail_jax._runtime.compilation.chosen_directory``), the two settings interleaved ``--repeats``
times: medians (min-max) of the process's wall time and of the integration time the result file
records (``wall_time - compile_time``), and the steps (an adaptive run's may differ: XLA compiles
different parallel code, and so different round-off, for each pool).

Cases (``--cases``, default all but ``15h``):

* ``paper600``: the default config, 600 s (the README's first command);
* ``15h``: ``examples/sail_angle_30.toml``, the paper's 15 h case;
* ``ros600``: the default config, ROS34PW2 at rtol 1e-7, 600 s;
* ``lumped4x8``: ``bench_exudyn.py``'s free-spinning 4 x 8 lumped sail, fixed RK4 at 1/32 s, 2 000 s;
* ``lumped12x20``: its 12 x 20 sail, fixed RK4 at 1/128 s, 250 s;
* ``deploy4000``: ``examples/deployment_1km_10km.toml``, the first 4 000 s (Dopri8).

Written to ``results/threads.md`` (or ``--out``).

    python benchmarks/bench_threads.py
    python benchmarks/bench_threads.py --cases 15h lumped4x8 --repeats 3
"""

import argparse
import os
import tempfile
from pathlib import Path

import xarray as xr

from _table import write_table
from bench_exudyn import case_config, esail_command, spread, timed, with_fixed_step

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "examples"


def configs():
    """Case name -> an esail_jax Config (built here, written to TOML for the process)."""
    import esail_jax as es

    default = es.default_config()
    return {
        "paper600": default.replace(**{"output.duration": 600.0}),
        "15h": es.load_config(EXAMPLES / "sail_angle_30.toml"),
        "ros600": default.replace(**{"solver.method": "ros34pw2", "solver.rtol": 1e-7, "solver.atol": 1e-7,
                                     "output.duration": 600.0}),
        "lumped4x8": with_fixed_step(case_config(4, 8, 1000.0, 2000.0, 1.0), 32),
        "lumped12x20": with_fixed_step(case_config(12, 20, 1000.0, 250.0, 1.0), 128),
        "deploy4000": es.load_config(EXAMPLES / "deployment_1km_10km.toml").replace(**{"output.duration": 4000.0}),
    }


def esail_run(toml, out, nproc):
    """One ``esail run`` process with ``NPROC=nproc``: (wall s, integration s, steps)."""
    wall = timed(esail_command(toml, out) + ["--no-progress"], {**os.environ, "NPROC": str(nproc)})
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        return wall, float(ds.attrs["wall_time"] - ds.attrs["compile_time"]), int(ds.attrs["num_steps"])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["paper600", "ros600", "lumped4x8", "lumped12x20", "deploy4000"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=str(HERE / "results" / "threads.md"))
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    settings = {"one thread (esail run's default)": 1, f"XLA's default ({cores} threads)": cores}
    known = configs()
    lines = [f"esail run, whole processes, cache filled; {args.repeats} interleaved repeats, medians (min-max); "
             f"{cores} cores; load before: {os.getloadavg()[0]:.2f}", "",
             "| case | threads | process (s) | integration (s) | steps |", "| --- | --- | --- | --- | --- |"]
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            toml, out = Path(tmp) / f"{case}.toml", Path(tmp) / f"{case}.nc"
            toml.write_text(known[case].to_toml())
            for nproc in settings.values():
                esail_run(toml, out, nproc)  # fills the cache for this setting
            got = {name: [] for name in settings}
            for _ in range(args.repeats):
                for name, nproc in settings.items():
                    got[name].append(esail_run(toml, out, nproc))
            for name, runs in got.items():
                walls, integration, steps = zip(*runs)
                lines.append(f"| {case} | {name} | {spread(walls)} | {spread(integration)} | "
                             f"{', '.join(sorted({f'{s:,}'.replace(',', ' ') for s in steps}))} |")
            print(lines[-2], lines[-1], sep="\n", flush=True)
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
