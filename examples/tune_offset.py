"""Tune the spin-plane offset at sail angle 30 deg to minimise nutation; sweep beside it.

Objective (``es.OBJECTIVES["nutation"]``): RMS of the transverse hub rates
``w_by``, ``w_bz`` over the run (mrad/s). Starting from Type I (offset
-H/2 = -0.5 m) or Type III (+0.5 m), Adam moves ``attitude.spin_plane_offset``;
a sweep of the objective over offsets in [-0.5, 0.5] m (one batched
``jax.vmap`` run) shows its shape. The paper (section 3.3) concludes that
Type II (offset 0, spin plane through the hub CM) is best.

Gradients: spinning EQUILIBRIUM start, window ``--window`` s (default
1200 s; the unstretched start would make the window meaningless past
~600 s). Reduced discretisation (stated): 12 x 10 km main tethers with
``--elements`` 2 elements, 1-element aux tethers, thrust on, Dopri8 at
rtol = atol = 1e-7, smooth tension, no control.

    python examples/tune_offset.py --start I      # writes examples/out/tune_offset_*.png
"""

import argparse
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import esail_jax as es
from esail_jax import observables_fn
from esail_jax import OBJECTIVES, tune


def base_config(args, offset):
    return es.default_config().replace(**{
        "main_tether.count": args.count, "main_tether.elements": args.elements, "aux_tether.elements": 1,
        "attitude.sail_angle_deg": 30.0, "attitude.spin_plane_offset": offset,
        "solver.tension_model": "smooth", "initial.state": "equilibrium",
        "solver.method": "dopri8", "solver.rtol": 1e-7, "solver.atol": 1e-7,
        "output.duration": args.window, "output.save_interval": 20.0, "output.progress": False,
    })


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--start", choices=("I", "III"), default="I")
    parser.add_argument("--count", type=int, default=12)
    parser.add_argument("--elements", type=int, default=2)
    parser.add_argument("--window", type=float, default=1200.0)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--optimizer", choices=("adam", "lbfgs"), default="adam")
    parser.add_argument("--learning-rate", type=float, default=0.15)
    parser.add_argument("--sweep", type=int, default=11)
    parser.add_argument("--out", default="examples/out")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = -0.5 if args.start == "I" else 0.5
    cfg = base_config(args, start)

    # sweep: one compile, all offsets batched
    t0 = time.perf_counter()
    f = observables_fn(cfg, wrt=["attitude.spin_plane_offset"], adjoint="checkpoint")
    offsets = np.linspace(-0.5, 0.5, args.sweep)

    @eqx.filter_jit
    def sweep(f, xs):
        def one(x):
            v = {"attitude.spin_plane_offset": x}
            return OBJECTIVES["nutation"](f(v), f.ts, f.params_for(v))
        return jax.vmap(one)(xs)

    values = np.asarray(sweep(f, jnp.asarray(offsets)))
    print(f"sweep: {time.perf_counter() - t0:.0f} s wall")
    for x, v in zip(offsets, values):
        print(f"  offset {x:+.3f} m: nutation RMS {v:.6f} mrad/s")

    t0 = time.perf_counter()
    result = tune(cfg, ["attitude.spin_plane_offset"], objective="nutation", optimizer=args.optimizer,
                  steps=args.steps, learning_rate=args.learning_rate,
                  callback=lambda i, loss, v: print(f"step {i + 1}: loss {loss:.6f} {v}", flush=True))
    print(f"tuning: {time.perf_counter() - t0:.0f} s wall")
    tag = f"{args.start}_{args.optimizer}"
    result.write(out / f"tune_offset_{tag}.toml")
    best = offsets[int(np.argmin(values))]
    lines = [
        f"tune_offset: start Type {args.start} (offset {start:+.2f} m), sail angle 30 deg, "
        f"{args.count} x 10 km, {args.elements} elements, window {args.window:g} s, equilibrium start",
        f"objective (RMS w_by,w_bz, mrad/s): {result.initial_loss:.6f} -> {result.final_loss:.6f} "
        f"in {args.steps} {args.optimizer} steps; offset {start:+.4f} -> {result.params['attitude.spin_plane_offset']:+.4f} m "
        f"(best iterate {result.best_params['attitude.spin_plane_offset']:+.4f} m, loss {np.nanmin(result.history):.6f})",
        f"sweep minimum: offset {best:+.3f} m ({values.min():.6f}); Type II (0 m): "
        f"{values[np.argmin(np.abs(offsets))]:.6f}; Type I: {values[0]:.6f}; Type III: {values[-1]:.6f}",
    ]
    text = "\n".join(lines)
    print(text)
    (out / f"tune_offset_{tag}.txt").write_text(text + "\n" + "\n".join(
        f"{x:+.4f} {v:.8f}" for x, v in zip(offsets, values)) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(offsets, values, "o-", label="sweep")
    ax[0].plot(result.values[:, 0], result.history, "x--", color="C3", label=f"{args.optimizer} iterates")
    for name, x in (("I", -0.5), ("II", 0.0), ("III", 0.5)):
        ax[0].axvline(x, color="k", lw=0.5, ls=":")
        ax[0].text(x, values.max(), f" {name}", va="top")
    ax[0].set(xlabel="spin-plane offset (m)", ylabel="RMS(w_by, w_bz) (mrad/s)",
              title=f"nutation at sail angle 30 deg ({args.window:g} s)")
    ax[0].legend()
    ax[1].plot(result.history, "o-")
    ax[1].set(xlabel=f"{args.optimizer} step", ylabel="objective (mrad/s)", title="loss history")
    fig.tight_layout()
    fig.savefig(out / f"tune_offset_{tag}.png", dpi=110)
    print(f"wrote {out / f'tune_offset_{tag}.png'}")


if __name__ == "__main__":
    main()
