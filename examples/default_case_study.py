"""Why does the hub tumble in the default case? Candidate modelling choices, side by side.

The paper's case (Table 1: 12 main tethers of 10 km, 10 elements each, an
auxiliary ring of 4 elements per chord, Type II) at a sail angle of 30 deg,
started as the paper states it ("nominal tether length and zero tension"),
sees the hub leave the sail: its nutation grows from ~0.1 deg to over
100 deg within 1000 s. Du, Zhu & Li (2021), sections 3.1-3.3, report a
steady sail and a stable Type II configuration. This script runs the full
structure under a few candidate choices, one at a time, and tabulates the
observables that tell whether the hub stays with the sail
(docs/model.md section 6 has the table and what it shows):

    A        the paper's stated start: initial.state = "unstretched"
    B        the spinning equilibrium (the project's default start)
    C        unstretched, aux_tether.linear_density = 2.704e-6 (Kapton)
    D        unstretched, hub.radius = 10 m (spin inertia x100)
    E01, E1  unstretched, Kelvin-Voigt damping 0.1 s / 1 s on all tethers
    F        unstretched, fixed-step ros34pw2 with dt0 = 0.05 s
    G, H     diagnostics: hub mass 1e5 kg (inertia x100, anchors unchanged);
             hub height 3 m (spin about the minor axis)

    python examples/default_case_study.py                        # all cases, 1000 s
    python examples/default_case_study.py --cases A B --duration 300
    python examples/default_case_study.py --table-only           # rebuild the table from saved runs

Each run is written to ``<out>/<case>.nc``; the table goes to stdout and
``<out>/table.md``. A case still integrating after ``--max-wall`` seconds is
stopped cleanly (as by Ctrl-C) and its partial result kept.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import xarray as xr

import esail_jax as es

CASES = {
    "A": ("unstretched start (the paper's)", {}),
    "B": ("equilibrium start (the default)", {"initial.state": "equilibrium"}),
    "C": ("aux density 2.704e-6 kg/m (Kapton)", {"aux_tether.linear_density": 2.704e-6}),
    "D": ("hub radius 10 m (J_spin x100)", {"hub.radius": 10.0}),
    "E01": ("tether damping 0.1 s", {"main_tether.damping": 0.1, "aux_tether.damping": 0.1}),
    "E1": ("tether damping 1 s", {"main_tether.damping": 1.0, "aux_tether.damping": 1.0}),
    "F": ("ros34pw2, fixed dt 0.05 s", {"solver.method": "ros34pw2", "solver.adaptive": False,
                                        "solver.dt0": 0.05}),
    # diagnostics: what sets the hub's tilt frequency sqrt(k / J_t), k ~ m r T / 2
    "G": ("hub mass 1e5 kg (J x100, same anchors)", {"hub.mass": 1.0e5}),
    "H": ("hub height 3 m (J_t 1000 > J_spin 500)", {"hub.height": 3.0}),
}

TIMES = (100.0, 300.0, 600.0, 800.0, 1000.0)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--duration", type=float, default=1000.0, help="simulated time, s")
    p.add_argument("--save-interval", type=float, default=10.0, help="interval between saves, s")
    p.add_argument("--sail-angle", type=float, default=30.0, help="attitude.sail_angle_deg")
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES), metavar="CASE",
                   help=f"cases to run (of: {', '.join(CASES)})")
    p.add_argument("--out", type=Path, default=Path("default_case_study"), help="output directory")
    p.add_argument("--max-wall", type=float, default=900.0, help="stop a case after this many wall seconds")
    p.add_argument("--table-only", action="store_true", help="only rebuild the table from <out>/<case>.nc")
    return p.parse_args(argv)


def config_for(case, args):
    """The default config with this study's common settings (unstretched) and the case's overrides."""
    return es.default_config().replace(**{
        "initial.state": "unstretched",
        "attitude.sail_angle_deg": args.sail_angle,
        "output.duration": args.duration,
        "output.save_interval": args.save_interval,
        "output.progress": False,
        **CASES[case][1],
    })


def run_case(case, args):
    """Simulate one case (stopped cleanly after ``args.max_wall`` s) and write ``<out>/<case>.nc``."""
    cfg = config_for(case, args)
    timer = threading.Timer(args.max_wall, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.daemon = True
    start = time.perf_counter()
    timer.start()
    try:
        ds = es.simulate(cfg, progress=False, handle_signals=True)
    finally:
        timer.cancel()
    wall = time.perf_counter() - start
    ds.attrs["study_wall_time"] = wall
    ds.attrs["study_case"] = case
    path = args.out / f"{case}.nc"
    es.write_dataset(ds, path)
    print(f"[{case}] {ds.attrs['status']}: {ds.attrs['message']}; {wall:.1f} s wall, "
          f"{ds.attrs['num_accepted_steps']} accepted / {ds.attrs['num_rejected_steps']} rejected steps; "
          f"wrote {path}", flush=True)
    return ds


# --------------------------------------------------------------------------
# The table


def _at(ds, t):
    """The dataset at saved time ``t``, or None if the run did not reach it."""
    if ds.sizes.get("time", 0) == 0 or float(ds.time[-1]) < t - 1e-6:
        return None
    return ds.sel(time=t, method="nearest")


def _first_above(ds, deg):
    """The first saved time at which the nutation angle exceeds ``deg`` degrees, or None."""
    nut = np.degrees(ds["nutation_angle"].values)
    idx = np.nonzero(nut > deg)[0]
    return float(ds.time.values[idx[0]]) if idx.size else None


def _fmt(x, spec):
    return "-" if x is None else format(x, spec)


def case_rows(case, ds):
    """Summary cells of one run, and one row per sample time."""
    a = ds.attrs
    acc, rej = int(a["num_accepted_steps"]), int(a["num_rejected_steps"])
    head = {
        "case": case,
        "what": CASES.get(case, ("?",))[0],
        "status": f"{a['status']} (t_end {float(a['t_end']):.0f} s)",
        "wall_s": float(a.get("study_wall_time", a.get("wall_time", float("nan")))),
        "compile_s": a.get("compile_time"),
        "accepted": acc,
        "rejected": rej,
        "rej_pct": 100.0 * rej / max(acc + rej, 1),
        "nut_1deg": _first_above(ds, 1.0),
        "nut_10deg": _first_above(ds, 10.0),
        "max_nut": float(np.degrees(ds["nutation_angle"].max())) if ds.sizes.get("time") else None,
    }
    rows = []
    for t in TIMES:
        s = _at(ds, t)
        if s is None:
            rows.append({"t": t})
            continue
        rows.append({
            "t": t,
            "spin": float(s["spin_rate"]),
            "hub_spin": float(s["hub_spin_rate"]),
            "nut": float(np.degrees(s["nutation_angle"])),
            "lib": float(np.degrees(np.max(np.abs(s["libration_angle"].values)))),
            "tmin": float(s["tension_main"].min()),
            "tmax": float(s["tension_main"].max()),
            "cone": float(np.degrees(s["coning_angle_mean"])),
        })
    return head, rows


def markdown(results):
    """Two markdown tables: one line per case (cost, outcome) and one line per case and time."""
    out = ["| case | what | status | wall s | compile s | accepted | rejected | rejected % "
           "| nut > 1 deg at s | nut > 10 deg at s | max nut deg |",
           "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    detail = ["| case | t s | spin_rate rad/s | hub_spin_rate rad/s | nutation deg | max abs libration deg "
              "| tension_main min N | tension_main max N | coning_angle_mean deg |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for case, ds in results.items():
        h, rows = case_rows(case, ds)
        out.append(f"| {case} | {h['what']} | {h['status']} | {h['wall_s']:.0f} | {_fmt(h['compile_s'], '.0f')} "
                   f"| {h['accepted']} | {h['rejected']} | {h['rej_pct']:.0f} | {_fmt(h['nut_1deg'], '.0f')} "
                   f"| {_fmt(h['nut_10deg'], '.0f')} | {_fmt(h['max_nut'], '.3g')} |")
        for r in rows:
            if "spin" not in r:
                detail.append(f"| {case} | {r['t']:.0f} | (not reached) | | | | | | |")
                continue
            detail.append(f"| {case} | {r['t']:.0f} | {r['spin']:.5f} | {r['hub_spin']:.5f} | {r['nut']:.3g} "
                          f"| {r['lib']:.3g} | {r['tmin']:.3g} | {r['tmax']:.3g} | {r['cone']:.3g} |")
    return "\n".join(out) + "\n\n" + "\n".join(detail) + "\n"


def main(argv=None):
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for case in args.cases:
        if args.table_only:
            path = args.out / f"{case}.nc"
            if path.exists():
                results[case] = xr.load_dataset(path)
            continue
        print(f"[{case}] {CASES[case][0]} ...", flush=True)
        results[case] = run_case(case, args)
    table = markdown(results)
    print("\n" + table)
    (args.out / "table.md").write_text(table, encoding="utf-8")
    print(f"wrote {args.out / 'table.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
