"""Tune the spin-control gains of the 10 km sail (hub + remote-unit control) with Adam.

Objective (``es.OBJECTIVES["spin_rate"]``): time-integrated squared
spin-rate error (sail and hub, normalised by the initial gap) plus a
control-effort penalty (``(tau/tau_max)^2 + mean (F_i/F_max)^2``, weight
0.05), with the smooth (tanh) saturation active at the paper's limits
(0.01 N m, 0.01 N).

Gradients: from the spinning EQUILIBRIUM start (the unstretched start's
motion is unpredictable past ~600 s, so its gradients would be
meaningless), over a tuning window of ``--window`` s (default 1800 s).
The before/after comparison is a plain forward run over ``--horizon`` s
(default 5 h): time for the sail spin rate to come within 1% of the gap
``w_des - w0`` (and stay), and the control effort (time integrals of
``|tau_c|`` and ``sum_i |F_i|``).

Reduced discretisation (stated): ``--count`` 12 tethers of 10 km with
``--elements`` 2 elements each, 1-element aux tethers, Dopri8 at
rtol = atol = 1e-7. The paper's gains 10 (both) are the starting point.

    python examples/tune_gains.py                 # writes examples/out/tune_gains_*.png
"""

import argparse
import time
from pathlib import Path

import numpy as np

import esail_jax as es
from esail_jax import tune


def base_config(args, duration, save):
    return es.default_config().replace(**{
        "main_tether.count": args.count, "main_tether.elements": args.elements, "aux_tether.elements": 1,
        "control.mode": "hub+remote", "control.gain_hub": 10.0, "control.gain_remote": 10.0,
        "control.saturation": "smooth", "solver.tension_model": "smooth", "initial.state": "equilibrium",
        "solver.method": "dopri8", "solver.rtol": 1e-7, "solver.atol": 1e-7,
        "output.duration": duration, "output.save_interval": save, "output.progress": False,
    })


def settle_time(ds, frac=0.01):
    """First time after which |w_t - w_des| stays <= frac |w_des - w0| (s), or nan."""
    w = ds.spin_rate.values
    w_des = 0.0045  # control.desired_spin_rate of the paper
    gap = abs(w_des - w[0])
    bad = np.abs(w - w_des) > frac * gap
    if bad[-1]:
        return float("nan")
    idx = np.nonzero(bad)[0]
    return float(ds.time.values[idx[-1] + 1] if idx.size else ds.time.values[0])


def effort(ds):
    t = ds.time.values
    tau = np.abs(ds.control_torque.values)
    force = np.abs(ds.control_force.values).sum(axis=1)
    return float(np.trapezoid(tau, t)), float(np.trapezoid(force, t))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--count", type=int, default=12)
    parser.add_argument("--elements", type=int, default=2)
    parser.add_argument("--window", type=float, default=1800.0)
    parser.add_argument("--horizon", type=float, default=18000.0)
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--learning-rate", type=float, default=0.4)
    parser.add_argument("--out", default="examples/out")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    cfg = base_config(args, args.window, 30.0)
    t0 = time.perf_counter()
    result = tune(cfg, ["control.gain_hub", "control.gain_remote"], objective="spin_rate",
                  optimizer="adam", steps=args.steps, learning_rate=args.learning_rate,
                  callback=lambda i, loss, v: print(f"step {i + 1}: loss {loss:.5f} {v}", flush=True))
    print(f"tuning: {time.perf_counter() - t0:.0f} s wall")
    result.write(out / "tune_gains.toml")
    tuned = result.params

    rows = []
    runs = {}
    for label, gains in (("paper gains 10", (10.0, 10.0)),
                         ("tuned", (tuned["control.gain_hub"], tuned["control.gain_remote"]))):
        c = base_config(args, args.horizon, 60.0).replace(**{"control.gain_hub": gains[0],
                                                            "control.gain_remote": gains[1]})
        ds = es.simulate(c)
        runs[label] = ds
        ts = settle_time(ds)
        e_tau, e_f = effort(ds)
        rows.append((label, gains, ts, e_tau, e_f, ds.attrs["status"]))

    lines = [f"tune_gains: {args.count} x 10 km tethers, {args.elements} elements, aux 1 element; "
             f"tuned over {args.window:g} s from the equilibrium start; evaluated over {args.horizon:g} s",
             f"loss {result.initial_loss:.5f} -> {result.final_loss:.5f} in {args.steps} Adam steps",
             f"{'case':16s} {'gain_hub':>9s} {'gain_remote':>11s} {'t(1% gap) s':>12s} "
             f"{'int|tau| N m s':>14s} {'int sum|F| N s':>14s} status"]
    for label, gains, ts, e_tau, e_f, status in rows:
        lines.append(f"{label:16s} {gains[0]:9.3f} {gains[1]:11.3f} {ts:12.0f} {e_tau:14.2f} {e_f:14.2f} {status}")
    text = "\n".join(lines)
    print(text)
    (out / "tune_gains.txt").write_text(text + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for label, ds in runs.items():
        ax[0].plot(ds.time / 3600, ds.spin_rate, label=label)
        ax[1].plot(ds.time / 3600, ds.control_force.sum("tether"), label=label)
    ax[0].axhline(0.0045, color="k", lw=0.5, ls="--")
    ax[0].set(xlabel="time (h)", ylabel="sail spin rate (rad/s)", title="spin-up")
    ax[1].set(xlabel="time (h)", ylabel="sum of RU control forces (N)", title="control effort")
    ax[0].legend()
    ax[2].semilogy(result.history, "o-")
    ax[2].set(xlabel="Adam step", ylabel="objective", title="loss history")
    fig.tight_layout()
    fig.savefig(out / "tune_gains.png", dpi=110)
    print(f"wrote {out / 'tune_gains.png'}")


if __name__ == "__main__":
    main()
