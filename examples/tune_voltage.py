"""Tune the sail-angle voltage law by gradient in a gusty wind; test it on a wind it has not seen.

The light sail of ``examples/voltage_control.py`` (4 x 1 km, 0.3 kg remote
units, no aux ring), on its orbit, commanded from 30 to 31 deg in a
synthetic log-normal wind. Objective (``es.OBJECTIVES["sail_angle"]``):
the RMS sail-angle error (deg) over the run. Tuned: ``voltage_control.gain``
and ``voltage_control.margin`` with Adam, through the whole coupled
simulation (checkpointed reverse mode), on wind seed 1. Then both the
hand-set law and the tuned one fly the same step in wind seed 2 (held out)
and in seed 1, and the table compares them. The smooth (tanh) modulation
and tension laws keep the objective differentiable.

    python examples/tune_voltage.py [-o results/tune_voltage] [--steps 6] [--window 1800]
"""

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import esail_jax as es  # noqa: E402
from esail_jax import OBJECTIVES, tune  # noqa: E402

HAND = {"voltage_control.gain": 20.0, "voltage_control.margin": 0.2}
"""The hand-set law: full modulation beyond 2.9 deg of error, 20 % of the thrust held back."""


def config(window, seed, **changes):
    return es.default_config().replace(**{
        "main_tether.count": 4, "main_tether.length": 1000.0, "main_tether.elements": 2, "aux_tether.enabled": False,
        "remote_unit.mass": 0.3, "attitude.sail_angle_deg": 30.0, "voltage_control.mode": "sail_angle",
        "voltage_control.sail_angle_deg": 31.0, "control.saturation": "smooth", "solver.tension_model": "smooth",
        "environment.wind_model": "synthetic", "environment.wind_seed": seed, "output.duration": window,
        "output.save_interval": 30.0, "output.progress": False, **HAND, **changes,
    })


def rms_error(ds, cfg):
    """The objective of a finished run (deg)."""
    import jax.numpy as jnp

    from esail_jax import model_from_config

    obs = {"sail_angle": jnp.asarray(ds.sail_angle.values)}
    return float(OBJECTIVES["sail_angle"](obs, jnp.asarray(ds.time.values), model_from_config(cfg).params))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="results/tune_voltage", help="output folder")
    parser.add_argument("--steps", type=int, default=6, help="Adam steps")
    parser.add_argument("--window", type=float, default=1800.0, help="run length (s), tuning and test")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    result = tune(config(args.window, seed=1), params=list(HAND), objective="sail_angle", steps=args.steps,
                  learning_rate=0.3, callback=lambda k, loss, v: print(f"step {k}: {loss:.5f} deg  {v}"))
    wall = time.perf_counter() - t0
    tuned = {k: float(v) for k, v in result.best_params.items()}
    rows, runs = {}, {}
    for label, values in (("hand-set", HAND), ("tuned", tuned)):
        for seed in (1, 2):
            cfg = config(args.window, seed, **values)
            ds = es.simulate(cfg)
            runs[label, seed] = ds
            rows[label, seed] = rms_error(ds, cfg)
    lines = [
        f"tuning: {len(result.history) - 1} Adam steps on wind seed 1, {wall:.0f} s wall (compile included); "
        f"loss {result.history[0]:.4f} -> {np.nanmin(result.history):.4f} deg",
        "",
        "| law | gain (1/rad) | margin | RMS error, seed 1 (trained), deg | RMS error, seed 2 (held out), deg |",
        "| --- | --- | --- | --- | --- |",
    ]
    for label, values in (("hand-set", HAND), ("tuned", tuned)):
        lines.append(f"| {label} | {values['voltage_control.gain']:.4g} | {values['voltage_control.margin']:.4g} | "
                     f"{rows[label, 1]:.4f} | {rows[label, 2]:.4f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    (out / "tune_voltage.md").write_text(text)

    fig, ax = plt.subplots(2, 1, figsize=(7, 6))
    for (label, seed), ds in runs.items():
        if seed == 2:
            ax[0].plot(ds.time.values, np.degrees(ds.sail_angle.values), label=label)
    ax[0].axhline(31.0, color="k", lw=0.5)
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("sail angle (deg), seed 2")
    ax[0].legend()
    ax[1].plot(result.history, "o-")
    ax[1].set_xlabel("Adam step")
    ax[1].set_ylabel("loss on seed 1 (deg)")
    fig.suptitle("Sail-angle law tuned by gradient, tested on a held-out wind")
    fig.tight_layout()
    fig.savefig(out / "tune_voltage.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
