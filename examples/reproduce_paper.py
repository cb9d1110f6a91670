"""Reproduce the numerical examples of Du, Zhu & Li, CNSNS 95 (2021) 105663, sections 3.1-3.3.

Runs the example configurations next to this script (no_thrust, sail_angle_0,
sail_angle_30, type_I, type_II, type_III), writes each result as NetCDF, draws
the paper's Figs 6, 7, 9-12 and 14-16 as PNG, and prints (and writes to
findings.txt) a table of the numbers behind the paper's statements.

The TOML files hold the paper's full case (12 x 10 main and 12 x 4 aux
elements, 15 h, from the spinning equilibrium), and by default this script
runs exactly that: five 15 h runs (type_II is sail_angle_30's case and runs
once) with the default RK4, about 12 minutes on a 2-core machine. A run whose configuration
matches a NetCDF file already in ``--out`` is loaded instead of rerun, so a
second call only redraws (``paper_conclusions.py`` runs the same cases:
``--out results/conclusions`` reuses its runs). ``--reduced`` runs 4 main / 2 aux elements for
1 h instead (a few minutes); ``--elements``, ``--duration`` etc. override
single settings.

    python examples/reproduce_paper.py                       # the paper's cases
    python examples/reproduce_paper.py --reduced             # a quick look
    python examples/reproduce_paper.py --only no_thrust      # Figs 6-7 only
    python examples/reproduce_paper.py --count 4 --elements 2 --aux-elements 1 \\
        --duration 20 --save-interval 5 --out /tmp/paper_smoke   # smoke test
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import paper_figures as pf  # noqa: E402

import esail_jax as es  # noqa: E402

RUNS = {
    "no_thrust": "section 3.1, no thrust, alpha 0, configuration II",
    "sail_angle_0": "section 3.2, thrust, alpha 0, configuration II",
    "sail_angle_30": "section 3.2, thrust, alpha 30, configuration II",
    "type_I": "section 3.3, thrust, alpha 30, configuration I",
    "type_II": "section 3.3, thrust, alpha 30, configuration II",
    "type_III": "section 3.3, thrust, alpha 30, configuration III",
}

ORBITAL_RATE = 1.99e-7  # rad/s, the heliocentric orbital rate at 1 au


REDUCED = {"elements": 4, "aux_elements": 2, "duration": 3600.0, "save_interval": 30.0}
"""``--reduced``: the discretisation and duration of a quick look."""


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description="Reproduce the paper's sections 3.1-3.3 (its full cases by default).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--reduced", action="store_true",
                   help="4 main / 2 aux elements for 1 h, saved every 30 s (the other options override)")
    p.add_argument("--elements", type=int, default=None, help="finite elements per main tether (paper: 10)")
    p.add_argument("--aux-elements", type=int, default=None, help="finite elements per auxiliary tether (paper: 4)")
    p.add_argument("--duration", type=float, default=None, help="simulated time, s (paper: 54000)")
    p.add_argument("--save-interval", type=float, default=None, help="interval between saved samples, s (files: 60)")
    p.add_argument("--count", type=int, default=None, help="number of main tethers (paper: 12)")
    p.add_argument("--out", type=Path, default=Path("results/paper"), help="output directory")
    p.add_argument("--only", nargs="+", metavar="NAME", choices=list(RUNS),
                   help=f"run only these cases (of: {', '.join(RUNS)})")
    args = p.parse_args(argv)
    for key, value in (REDUCED if args.reduced else {}).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    return args


def with_overrides(cfg, args):
    """The example config with the settings given on the command line (none: the paper's case)."""
    keys = {"count": "main_tether.count", "elements": "main_tether.elements",
            "aux_elements": "aux_tether.elements", "duration": "output.duration",
            "save_interval": "output.save_interval"}
    over = {dotted: getattr(args, name) for name, dotted in keys.items() if getattr(args, name) is not None}
    return cfg.replace(**over, **{"output.progress": False})


def stored_run(cfg, path):
    """The run of ``cfg`` stored at ``path``, or None (no file, not a run file, another configuration, or
    another method or tolerance than ``cfg`` resolves to today: an unset tolerance is the code's default)."""
    if not path.exists():
        return None
    try:
        ds = es.plot.load_run(path)
    except es.plot.RunFileError:
        return None
    choice = es.config.solver_choice(cfg)
    same = (ds.attrs.get("config") == cfg.to_toml() and ds.attrs.get("method") == choice.method
            and ds.attrs.get("rtol") == choice.rtol and ds.attrs.get("atol") == choice.atol)
    return ds if same else None


# --------------------------------------------------------------------------
# Findings


def _max_abs(ds, var, comp):
    return float(np.max(np.abs(ds[var].sel(axis=comp).values)))


def _rms(ds, var, comp):
    return float(np.sqrt(np.mean(ds[var].sel(axis=comp).values ** 2)))


def findings(results):
    """Rows ``(quantity, run, value, units, paper says / check)`` from the Datasets."""
    rows = []
    r = results

    if "no_thrust" in r:
        ds = r["no_thrust"]
        wy, wz = _max_abs(ds, "hub_omega_b", "y"), _max_abs(ds, "hub_omega_b", "z")
        rows += [
            ("max |w_by|", "no_thrust", f"{wy:.4g}", "rad/s", f"~ orbital rate {ORBITAL_RATE:.3g}"),
            ("max |w_bz|", "no_thrust", f"{wz:.4g}", "rad/s", f"~ orbital rate {ORBITAL_RATE:.3g}"),
            ("max(|w_by|,|w_bz|) - orbital rate", "no_thrust", f"{max(wy, wz) - ORBITAL_RATE:.3g}",
             "rad/s", "~ 0 (steady spin)"),
            ("max |coning angle|", "no_thrust",
             f"{np.degrees(np.max(np.abs(ds['coning_angle'].values))):.4g}", "deg", "~ 0 (flat sail)"),
        ]

    if "sail_angle_0" in r and "sail_angle_30" in r:
        d0 = float(r["sail_angle_0"]["sun_distance_increment"].values[-1])
        d30 = float(r["sail_angle_30"]["sun_distance_increment"].values[-1])
        rows += [
            ("final Sun-distance increment", "sail_angle_0", f"{d0:.6g}", "m", ""),
            ("final Sun-distance increment", "sail_angle_30", f"{d30:.6g}", "m",
             f"alpha 0 grows faster: {'yes' if d0 > d30 else 'NO'} (0 - 30 = {d0 - d30:.3g} m)"),
        ]

    for name in ("sail_angle_0", "sail_angle_30", "type_I", "type_II", "type_III"):
        if name in r:
            fx = r[name]["thrust_b"].sel(axis="x").values
            rows.append(("std thrust_b x", name, f"{np.std(fx):.4g}", "N",
                         f"oscillates with coning (mean {np.mean(fx):.4g} N)"))

    if "sail_angle_0" in r:
        ds = r["sail_angle_0"]
        fyz = max(_max_abs(ds, "thrust_b", "y"), _max_abs(ds, "thrust_b", "z"))
        fx = float(np.mean(np.abs(ds["thrust_b"].sel(axis="x").values)))
        rows.append(("max |thrust_b y,z|", "sail_angle_0", f"{fyz:.4g}", "N",
                     f"~ 0 (ratio to mean |F_x|: {fyz / fx if fx else float('nan'):.3g})"))

    types = [t for t in ("type_I", "type_II", "type_III") if t in r]
    if types:
        stats = {}
        for t in types:
            ds = r[t]
            stats[t] = (
                _rms(ds, "hub_omega_b", "y"),
                _rms(ds, "hub_omega_b", "z"),
                float(np.degrees(np.max(ds["nutation_angle"].values))),
            )
        names = ("RMS w_by", "RMS w_bz", "max nutation angle")
        units = ("rad/s", "rad/s", "deg")
        for j, (label, unit) in enumerate(zip(names, units)):
            smallest = min(types, key=lambda t: stats[t][j])
            for t in types:
                note = ""
                if len(types) == 3 and t == types[-1]:
                    note = f"II smallest: {'yes' if smallest == 'type_II' else 'NO'} (smallest: {smallest})"
                rows.append((label, t, f"{stats[t][j]:.4g}", unit, note))

    return rows


def format_table(rows, header):
    cols = ("quantity", "run", "value", "units", "paper / check")
    widths = [max(len(c), *(len(str(row[i])) for row in rows)) if rows else len(c) for i, c in enumerate(cols)]
    line = "  ".join(c.ljust(w) for c, w in zip(cols, widths)).rstrip()
    out = [header, "", line, "-" * len(line)]
    out += ["  ".join(str(v).ljust(w) for v, w in zip(row, widths)).rstrip() for row in rows]
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------


def main(argv=None):
    args = parse_args(argv)
    names = args.only or list(RUNS)
    names = [n for n in RUNS if n in names]
    args.out.mkdir(parents=True, exist_ok=True)

    first = with_overrides(es.load_config(HERE / f"{names[0]}.toml"), args)
    mt = first.main_tether
    header = (
        "Reproduction of Du, Zhu & Li (2021), sections 3.1-3.3: "
        f"{mt.count} main tethers x {mt.elements} elements, {first.aux_tether.elements} aux elements, "
        f"{first.output.duration:g} s ({first.output.duration / 3600:.3g} h), saved every "
        f"{first.output.save_interval:g} s (paper: 12 x 10, 4 aux elements, 54000 s)"
    )
    print(header)
    print(f"runs: {', '.join(names)}; output: {args.out}")
    print("(the first run compiles the model; runs sharing a structure reuse it)\n", flush=True)

    results, by_config = {}, {}
    for name in names:
        cfg = with_overrides(es.load_config(HERE / f"{name}.toml"), args)
        path = args.out / f"{name}.nc"
        ds = stored_run(cfg, path)
        stored = ds is not None
        if stored:
            print(f"[{name}] loaded {path} (the same configuration)", flush=True)
        elif cfg.to_toml() in by_config:
            ds = by_config[cfg.to_toml()]
            print(f"[{name}] the same configuration as a run above: reused", flush=True)
        else:
            print(f"[{name}] {RUNS[name]} ...", flush=True)
            start = time.perf_counter()
            ds = es.simulate(cfg, progress=False)
            wall = time.perf_counter() - start
            status = ds.attrs.get("status")
            print(f"[{name}] status {status}: {ds.attrs.get('message')} "
                  f"({ds.attrs.get('num_steps')} steps, {wall:.1f} s wall)", flush=True)
            if status != "ok":
                print(f"[{name}] WARNING: run did not complete; figures show the part computed", flush=True)
        by_config[cfg.to_toml()] = ds
        if not stored:
            try:
                es.write_dataset(ds, path)
                print(f"[{name}] wrote {path}", flush=True)
            except ImportError as err:  # h5netcdf without its h5py backend
                print(f"[{name}] WARNING: could not write {path}: {err}", flush=True)
        if ds.sizes.get("time", 0) > 0:
            results[name] = ds

    print()
    for stem, build, labels, single in pf.PAPER_FIGURES:
        if not all(run in results for run in labels.values()):
            print(f"skip {stem}: needs {', '.join(labels.values())}")
            continue
        runs = {label: results[run] for label, run in labels.items()}
        fig = build(next(iter(runs.values()))) if single else build(runs)
        path = args.out / f"{stem}.png"
        pf.save(fig, path)
        print(f"wrote {path}")

    table = format_table(findings(results), header)
    print("\n" + table)
    (args.out / "findings.txt").write_text(table, encoding="utf-8")
    print(f"wrote {args.out / 'findings.txt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
