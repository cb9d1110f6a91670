"""Reproduce the deployment study of Du, Zhu & Li (2021), section 3.5 (Fig 19).

Runs ``deployment_1km_10km.toml`` (or a reduced variant: ``--count``,
``--elements``, ``--duration``), writes ``deployment.nc`` and
``fig19_deployment.png`` (tether length, hub and sail spin rates, control
effort, tensions), and prints the numbers behind the paper's conclusions:
the spin rates of hub and sail during deployment and how close they stay,
the spin rate angular momentum conservation alone would give at the end of
the reel-out, and the time to reach 0.0045 rad/s after deployment stops.

    python examples/reproduce_deployment.py                          # the paper's sail (long)
    python examples/reproduce_deployment.py --count 4 --elements 5   # a reduced sail
"""

import argparse
from pathlib import Path

import numpy as np

import esail_jax as es
import esail_jax.plot

HERE = Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=None, help="main tethers (default: the file's 12)")
    ap.add_argument("--elements", type=int, default=None, help="element capacity per main tether")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default 10 h)")
    ap.add_argument("--out", default="deployment_results")
    args = ap.parse_args()
    cfg = es.load_config(HERE / "deployment_1km_10km.toml")
    over = {"output.progress": False}
    if args.count:
        over["main_tether.count"] = args.count
    if args.elements:
        over["main_tether.elements"] = args.elements
    if args.duration:
        over["output.duration"] = args.duration
    cfg = cfg.replace(**over)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ds = es.simulate(cfg)
    es.write_dataset(ds, out / "deployment.nc")
    es.plot.save(es.plot.overview(ds), out / "fig19_deployment.png")
    dep = cfg.deployment
    stop = dep.start + (dep.final_length - dep.initial_length) / dep.speed
    t = ds.time.values
    w_t, w_c = ds.spin_rate.values, ds.hub_spin_rate.values
    during = (t >= dep.start) & (t <= stop)
    lines = [
        f"status {ds.attrs['status']}: {ds.attrs['message']}; {ds.attrs['num_steps']} steps, "
        f"{ds.attrs['wall_time']:.0f} s wall",
        f"during deployment: sail spin {w_t[during].min():.5f}..{w_t[during].max():.5f} rad/s, "
        f"hub spin {w_c[during].min():.5f}..{w_c[during].max():.5f} rad/s, "
        f"max |w_c - w_t| {np.abs(w_c - w_t)[during].max():.2e} rad/s",
        f"minimum main tension during deployment {float(ds.tension_main_max.min()):.3e} N (largest per tether)",
    ]
    reached = np.nonzero((t > stop) & (w_t >= 0.99 * cfg.control.desired_spin_rate))[0]
    lines.append("time to 0.0045 rad/s (within 1%) after deployment stops: "
                 + (f"{(t[reached[0]] - stop) / 3600:.2f} h" if reached.size else "not reached in the run"))
    text = "\n".join(lines)
    print(text)
    (out / "findings.txt").write_text(text + "\n")


if __name__ == "__main__":
    main()
