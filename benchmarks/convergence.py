"""Convergence of coning angle, spin rate and root tension with elements per main tether.

Runs the paper's sail (12 + 12 tethers, Table 1, alpha 30 deg, Type II, thrust
on) from the spinning equilibrium for ``--duration`` s with 5, 10, 20, 40
elements per main tether and prints, at the final time, the mean coning
angle, the sail spin rate and the mean root tension, with each one's
difference from the finest discretisation. Writes ``results/convergence.txt``.

    python benchmarks/convergence.py --duration 600
"""

import argparse

import numpy as np

import esail_jax as es

from _table import write_table


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--elements", type=int, nargs="+", default=[5, 10, 20, 40])
    ap.add_argument("--initial", default="equilibrium", choices=["equilibrium", "unstretched"])
    ap.add_argument("--out", default="results/convergence.txt")
    args = ap.parse_args()
    rows = []
    for n in args.elements:
        cfg = es.default_config().replace(**{
            "attitude.sail_angle_deg": 30.0, "main_tether.elements": n, "initial.state": args.initial,
            "output.duration": args.duration, "output.save_interval": args.duration, "output.progress": False,
        })
        ds = es.simulate(cfg)
        last = ds.isel(time=-1)
        rows.append((n, np.degrees(float(last.coning_angle_mean)), float(last.spin_rate),
                     float(last.tension_main.mean()), ds.attrs["num_steps"], ds.attrs["status"]))
        print(rows[-1], flush=True)
    ref = rows[-1]
    lines = [f"# t = {args.duration:g} s, start = {args.initial}; differences from {ref[0]} elements",
             f"{'elements':>8} {'coning deg':>12} {'d coning':>10} {'spin rad/s':>13} {'d spin':>10} "
             f"{'root T N':>10} {'d T':>10} {'steps':>8} status"]
    for n, c, w, t, steps, status in rows:
        lines.append(f"{n:>8} {c:>12.6f} {c - ref[1]:>10.2e} {w:>13.8f} {w - ref[2]:>10.2e} "
                     f"{t:>10.6f} {t - ref[3]:>10.2e} {steps:>8} {status}")
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
