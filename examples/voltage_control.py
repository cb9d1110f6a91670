"""Attitude control by tether voltage: a commanded sail-angle step, and the sail angle held in gusty wind.

Two cases on a light sail (4 x 1 km tethers, 0.3 kg remote units, no aux
ring: a turn takes minutes, not days), from the spinning equilibrium:

* ``step`` — the commanded sail angle steps from 30 to 31 deg (gravity off,
  constant wind): how fast the sail turns, how much it wobbles, and the
  spin-up that keeping the angular momentum along the wind implies;
* ``gusty`` — 6 h on the orbit (gravity on) in a synthetic log-normal
  wind (seed 1), with every tether at a constant voltage and under the
  sail-angle law holding 30 deg: the Sun line turns by 0.04 deg an hour, so an
  uncontrolled sail's angle drifts; the law holds it while the thrust gusts.

Prints a table and writes ``voltage_control.md`` (the numbers) and PNG
figures to the output folder::

    python examples/voltage_control.py [-o results/voltage_control] [--hours 6]
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import esail_jax as es  # noqa: E402
from esail_jax import environment  # noqa: E402
from esail_jax.constants import MU_SUN  # noqa: E402
from esail_jax.model import model_from_config  # noqa: E402

LIGHT = {
    "main_tether.count": 4, "main_tether.length": 1000.0, "main_tether.elements": 2, "aux_tether.enabled": False,
    "remote_unit.mass": 0.3, "attitude.sail_angle_deg": 30.0, "output.progress": False,
    "voltage_control.gain": 200.0, "voltage_control.margin": 0.3,
}
"""The light sail of the tests (tests/test_voltage.py)."""


def momentum_angle(ds, cfg):
    """The angle (deg) of the angular momentum from the Sun line at each saved time."""
    p = model_from_config(cfg).params
    ref = np.array([np.asarray(environment.reference_orbit(t, p.sun_distance, MU_SUN, p.gravity)[0])
                    for t in ds.time.values])
    sun = ref / np.linalg.norm(ref, axis=1)[:, None]
    h = ds.angular_momentum.values
    return np.degrees(np.arccos(np.sum(h * sun, axis=1) / np.linalg.norm(h, axis=1))), h, sun


def step_case():
    """The 30 -> 31 deg step: numbers and the run."""
    cfg = es.default_config().replace(**{**LIGHT, "environment.gravity": False, "voltage_control.mode": "sail_angle",
                                         "voltage_control.sail_angle_deg": 31.0, "output.duration": 3000.0,
                                         "output.save_interval": 20.0})
    ds = es.simulate(cfg)
    alpha_h, h, sun = momentum_angle(ds, cfg)
    t = ds.time.values
    reach = t[np.argmax(alpha_h >= 30.95)]
    late = t >= 1500.0
    along = np.sum(h * sun, axis=1)
    size = np.linalg.norm(h, axis=1)
    return ds, {
        "time to 30.95 deg (momentum), s": reach,
        "max |alpha_H - 31| after 1500 s, deg": np.max(np.abs(alpha_h[late] - 31.0)),
        "max |alpha_n - 31| after 1500 s, deg": np.max(np.abs(np.degrees(ds.sail_angle.values[late]) - 31.0)),
        "H.s relative change": along[-1] / along[0] - 1.0,
        "|H| relative change": size[-1] / size[0] - 1.0,
        "cos(30)/cos(31) - 1": np.cos(np.radians(30)) / np.cos(np.radians(31)) - 1.0,
        "spin-up, rad/s (mean after 1500 s)": np.mean(ds.spin_rate.values[late]) - ds.spin_rate.values[0],
    }, alpha_h


def gusty_case(hours):
    """A day in gusty wind, constant voltage and the sail-angle law: numbers and the runs."""
    base = es.default_config().replace(**{**LIGHT, "environment.wind_model": "synthetic", "environment.wind_seed": 1,
                                          "output.duration": 3600.0 * hours, "output.save_interval": 300.0})
    runs, numbers = {}, {}
    for name, mode in (("constant voltage", "constant"), ("sail-angle law", "sail_angle")):
        cfg = base.replace(**{"voltage_control.mode": mode})
        ds = es.simulate(cfg)
        alpha_h, _, _ = momentum_angle(ds, cfg)
        runs[name] = (ds, alpha_h)
        numbers[name] = {
            "steps": ds.attrs["num_steps"],
            "alpha_H at the end - 30, deg": alpha_h[-1] - 30.0,
            "rms(alpha_H - 30), deg": np.sqrt(np.mean((alpha_h - 30.0) ** 2)),
            "max |alpha_n - 30|, deg": np.max(np.abs(np.degrees(ds.sail_angle.values) - 30.0)),
            "max nutation, deg": np.degrees(np.max(ds.nutation_angle.values)),
            "spin rate change, rad/s": ds.spin_rate.values[-1] - ds.spin_rate.values[0],
            "wind speed min..max, km/s": f"{ds.solar_wind_speed.values.min() / 1e3:.0f}..{ds.solar_wind_speed.values.max() / 1e3:.0f}",
        }
    return runs, numbers


def figures(step, alpha_step, runs, out):
    """Two figures: the step response, and the day in gusty wind."""
    fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    t = step.time.values
    ax[0].plot(t, np.degrees(step.sail_angle.values), label="spin-plane normal n")
    ax[0].plot(t, alpha_step, label="angular momentum H")
    ax[0].axhline(31.0, color="k", lw=0.5)
    ax[0].set_ylabel("sail angle (deg)")
    ax[0].legend()
    ax[1].plot(t, step.spin_rate.values * 1e3)
    ax[1].set_ylabel("spin rate (mrad/s)")
    ax[2].plot(t, step.voltage.values / 1e3)
    ax[2].set_ylabel("tether voltages (kV)")
    ax[2].set_xlabel("time (s)")
    fig.suptitle("Commanded sail-angle step 30 -> 31 deg (4 x 1 km, 0.3 kg RUs)")
    fig.tight_layout()
    fig.savefig(out / "voltage_step.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for name, (ds, alpha_h) in runs.items():
        hours = ds.time.values / 3600.0
        ax[0].plot(hours, alpha_h, label=name)
        ax[1].plot(hours, ds.spin_rate.values * 1e3, label=name)
    ds = next(iter(runs.values()))[0]
    ax[2].plot(ds.time.values / 3600.0, ds.solar_wind_speed.values / 1e3)
    ax[0].set_ylabel("sail angle of H (deg)")
    ax[0].legend()
    ax[1].set_ylabel("spin rate (mrad/s)")
    ax[2].set_ylabel("wind speed (km/s)")
    ax[2].set_xlabel("time (h)")
    fig.suptitle("Holding 30 deg on the orbit in a synthetic gusty wind (seed 1)")
    fig.tight_layout()
    fig.savefig(out / "voltage_gusty.png", dpi=120)
    plt.close(fig)


def table(title, rows):
    """A markdown table of ``{name: value}`` or ``{column: {name: value}}``."""
    first = next(iter(rows.values()))
    if isinstance(first, dict):
        cols = list(rows)
        lines = [f"| {title} | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
        for key in first:
            lines.append(f"| {key} | " + " | ".join(_fmt(rows[c][key]) for c in cols) + " |")
    else:
        lines = [f"| {title} | value |", "| --- | --- |"] + [f"| {k} | {_fmt(v)} |" for k, v in rows.items()]
    return "\n".join(lines)


def _fmt(v):
    return v if isinstance(v, str) else f"{v:.4g}"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="results/voltage_control", help="output folder")
    parser.add_argument("--hours", type=float, default=6.0, help="length of the gusty-wind case (h)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    step, step_numbers, alpha_step = step_case()
    runs, gusty_numbers = gusty_case(args.hours)
    figures(step, alpha_step, runs, out)
    text = (table("step 30 -> 31 deg", step_numbers) + "\n\n"
            + table(f"{args.hours:g} h, gusty wind", gusty_numbers) + "\n")
    print(text)
    (out / "voltage_control.md").write_text(text)


if __name__ == "__main__":
    main()
