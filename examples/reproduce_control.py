"""Reproduce the spin-rate control study of Du, Zhu & Li, CNSNS 95 (2021) 105663, section 3.4.

Runs the five example configurations next to this script:

* ``control_hub_10m`` (gain 2), ``control_hub_100m``, ``control_hub_1km``,
  ``control_hub_10km`` (gain 20): hub torque only (Fig 17);
* ``control_hub_remote_10km``: hub torque and remote-unit forces, gains 10 (Fig 18);

all from the steadily spinning equilibrium at 0.004 rad/s towards
w_des = 0.0045 rad/s for 10 h, thrust and gravity on. It writes each result
as NetCDF, the figures ``fig17_hub_control.png`` and
``fig18_hub_remote_control.png``, and prints (and writes to
``findings.txt``) the numbers behind the paper's conclusions.

The discretisation is the TOML files' (reduced: 1 element per main tether up
to 1 km, 5 for 10 km; see the files' headers for why); ``--elements`` /
``--aux-elements`` override it for every run, ``--duration`` shortens them.

    python examples/reproduce_control.py                       # all five, ~10 min on 2 cores
    python examples/reproduce_control.py --only control_hub_10m
    python examples/reproduce_control.py --duration 600 --out /tmp/control_smoke   # smoke test
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import esail_jax as es

HERE = Path(__file__).resolve().parent

HUB_RUNS = ["control_hub_10m", "control_hub_100m", "control_hub_1km", "control_hub_10km"]
REMOTE_RUN = "control_hub_remote_10km"
RUNS = HUB_RUNS + [REMOTE_RUN]
PAPER = {
    "control_hub_10m": "reaches w_des in < 2 h (gain 2)",
    "control_hub_100m": "reaches w_des in ~10 h (gain 20)",
    "control_hub_1km": "not controllable in 10 h (gain 20)",
    "control_hub_10km": "not controllable in 10 h (gain 20)",
    REMOTE_RUN: "reaches w_des in < 5 h, tethers stay taut (gains 10)",
}


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description="Reproduce the paper's section 3.4 (spin-rate control).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("results/control"), help="output directory")
    p.add_argument("--only", nargs="+", metavar="NAME", choices=RUNS, help=f"run only these (of: {', '.join(RUNS)})")
    p.add_argument("--duration", type=float, default=None, help="simulated time, s (default: the files' 36000)")
    p.add_argument("--save-interval", type=float, default=None, help="save interval, s (default: the files' 60)")
    p.add_argument("--elements", type=int, default=None, help="main-tether elements for every run (default: the files')")
    p.add_argument("--aux-elements", type=int, default=None, help="aux-tether elements for every run")
    return p.parse_args(argv)


def load(name, args):
    """The example config ``name`` with the command line's overrides."""
    cfg = es.load_config(HERE / f"{name}.toml")
    over = {"output.progress": False}
    if args.duration is not None:
        over["output.duration"] = args.duration
        over["output.save_interval"] = min(cfg.output.save_interval, args.duration / 10.0)
    if args.save_interval is not None:
        over["output.save_interval"] = args.save_interval
    if args.elements is not None:
        over["main_tether.elements"] = args.elements
    if args.aux_elements is not None:
        over["aux_tether.elements"] = args.aux_elements
    return cfg.replace(**over)


def first_time_within(t, w, w_des, gap, frac):
    """First saved time with |w_des - w| <= frac * gap, and the time after which it stays so (NaN if never)."""
    inside = np.abs(w_des - w) <= frac * gap
    first = t[np.argmax(inside)] if inside.any() else np.nan
    if not inside[-1]:
        return first, np.nan
    outside = np.nonzero(~inside)[0]
    settled = t[0] if outside.size == 0 else t[min(outside[-1] + 1, t.size - 1)]
    return first, settled


def hours(x):
    return "never" if not np.isfinite(x) else f"{x / 3600:.2f} h"


def metrics(name, ds):
    """Numbers behind the paper's statements for one run (dict)."""
    cfg = es.load_config(HERE / f"{name}.toml")
    t = ds.time.values
    w_t, w_c = ds.spin_rate.values, ds.hub_spin_rate.values
    w_des, w0 = cfg.control.desired_spin_rate, cfg.hub.spin_rate
    gap = w_des - w0
    out = {
        "status": ds.attrs["status"],
        "t_end": float(t[-1]),
        "steps": int(ds.attrs["num_steps"]),
        "wall": float(ds.attrs["wall_time"]),
        "w_t_end": float(w_t[-1]),
        "w_c_end": float(w_c[-1]),
        "gap_closed_t": float((w_t[-1] - w0) / gap),  # fraction of the gap closed at the end, sail
        "gap_closed_c": float((w_c[-1] - w0) / gap),  # hub
        "max_abs_torque": float(np.max(np.abs(ds.control_torque.values))),
        "max_abs_force": float(np.max(np.abs(ds.control_force.values))),
        "min_tension_main": float(ds.tension_main.min()),
        "min_tension_aux": float(ds.tension_aux.min()) if ds.sizes["aux"] else np.nan,
        "max_slack_elements": int(ds.slack_elements.max()),
        "momentum_input": float(np.trapezoid(ds.control_torque.values, t)),
    }
    for frac in (0.01, 0.001):
        first, settled = first_time_within(t, w_t, w_des, gap, frac)
        out[f"t_within_{frac:g}"] = float(first)
        out[f"t_settled_{frac:g}"] = float(settled)
    h = ds.angular_momentum.values
    out["J_total"] = float(np.linalg.norm(h[0]) / w0)
    return out


def fig17(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for ax, name, tag in zip(axes.flat, HUB_RUNS, "abcd"):
        if name not in results:
            ax.set_visible(False)
            continue
        ds = results[name]
        cfg = es.load_config(HERE / f"{name}.toml")
        th = ds.time.values / 3600
        ax.plot(th, ds.spin_rate.values, label="E-sail w_t")
        ax.plot(th, ds.hub_spin_rate.values, lw=0.8, alpha=0.7, label="hub w_c")
        ax.axhline(cfg.control.desired_spin_rate, color="k", ls="--", lw=0.8, label="w_des")
        ax.set_title(f"({tag}) L = {cfg.main_tether.length:g} m, gain {cfg.control.gain_hub:g}")
        ax.set_ylabel("spin rate (rad/s)")
        ax.set_ylim(0.0039, 0.0047)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time (h)")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("Fig 17: spin-rate control by the hub torque only (tau_max 0.01 N m)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig18(ds, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = es.load_config(HERE / f"{REMOTE_RUN}.toml")
    th = ds.time.values / 3600
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    ax = axes[0, 0]
    ax.plot(th, ds.spin_rate.values, label="E-sail w_t")
    ax.plot(th, ds.hub_spin_rate.values, lw=0.8, alpha=0.7, label="hub w_c")
    ax.axhline(cfg.control.desired_spin_rate, color="k", ls="--", lw=0.8, label="w_des")
    ax.set_ylabel("spin rate (rad/s)")
    ax.set_title("(a) spin rate")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    ax.plot(th, ds.tension_main.values[:, 0], label="main tether 1 (root)")
    ax.plot(th, ds.tension_aux.values[:, 0], label="aux tether 1 (max)")
    ax.set_ylabel("tension (N)")
    ax.set_title("(b) tensions")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    ax.plot(th, ds.control_torque.values)
    ax.set_ylabel("control torque (N m)")
    ax.set_title("(c) hub control torque")
    ax = axes[1, 1]
    ax.plot(th, ds.control_force.values[:, 0])
    ax.set_ylabel("control force (N)")
    ax.set_title("(d) remote-unit control force (each)")
    for a in axes.flat:
        a.grid(alpha=0.3)
    for a in axes[-1]:
        a.set_xlabel("time (h)")
    fig.suptitle("Fig 18: hub + remote-unit control, L = 10 km, gains 10")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(all_metrics):
    lines = []
    for name, m in all_metrics.items():
        lines += [
            f"{name}: paper: {PAPER[name]}",
            f"  status {m['status']}, {m['t_end']:.0f} s simulated, {m['steps']} steps, {m['wall']:.1f} s wall",
            f"  J_total {m['J_total']:.4g} kg m^2; momentum input by the hub {m['momentum_input']:.4g} N m s",
            f"  w_t end {m['w_t_end']:.6f} rad/s ({100 * m['gap_closed_t']:.2f}% of the gap closed), "
            f"w_c end {m['w_c_end']:.6f} rad/s ({100 * m['gap_closed_c']:.2f}%)",
            f"  w_t first within 1% of the gap at {hours(m['t_within_0.01'])} "
            f"(stays within from {hours(m['t_settled_0.01'])}); within 0.1% at {hours(m['t_within_0.001'])}",
            f"  max |tau_c| {m['max_abs_torque']:.4g} N m, max |F_r| {m['max_abs_force']:.4g} N",
            f"  min root tension (main) {m['min_tension_main']:.4g} N, min aux tension {m['min_tension_aux']:.4g} N, "
            f"max slack main elements {m['max_slack_elements']}",
        ]
    return "\n".join(lines)


def main(argv=None):
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.only or RUNS
    results, all_metrics = {}, {}
    for name in names:
        cfg = load(name, args)
        start = time.perf_counter()
        print(f"running {name} ({cfg.main_tether.elements} + {cfg.aux_tether.elements} elements, "
              f"{cfg.output.duration:g} s) ...", flush=True)
        ds = es.simulate(cfg)
        print(f"  {ds.attrs['status']}: {ds.attrs['num_steps']} steps, {time.perf_counter() - start:.1f} s "
              f"(solve {ds.attrs['wall_time']:.1f} s)", flush=True)
        es.write_dataset(ds, args.out / f"{name}.nc")
        results[name] = ds
        all_metrics[name] = metrics(name, ds)
        print(report({name: all_metrics[name]}), flush=True)
    if any(n in results for n in HUB_RUNS):
        fig17(results, args.out / "fig17_hub_control.png")
    if REMOTE_RUN in results:
        fig18(results[REMOTE_RUN], args.out / "fig18_hub_remote_control.png")
    text = report(all_metrics)
    (args.out / "findings.txt").write_text(text + "\n")
    print("\n=== findings ===\n" + text)
    print(f"figures and NetCDF in {args.out}")
    return 0 if all(m["status"] == "ok" for m in all_metrics.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
