"""Attitude control by tether voltage: a sail-angle step, the angle held in gusty wind and for days on the orbit.

Three cases on a light sail (4 x 1 km tethers, 0.3 kg remote units, no aux
ring: a turn takes minutes, not days), from the spinning equilibrium:

* ``step`` — the commanded sail angle steps from 30 to 31 deg (gravity off,
  constant wind): how fast the sail turns, how much it wobbles, and the
  spin-up that keeping the angular momentum along the wind implies;
* ``gusty`` — 6 h on the orbit (gravity on) in a synthetic log-normal
  wind (seed 1), with every tether at a constant voltage and under the
  sail-angle law holding 30 deg: the Sun line turns by 0.04 deg an hour, so an
  uncontrolled sail's angle drifts; the law holds it while the thrust gusts;
* ``long`` — days on the orbit in a constant wind, the law holding +30 and
  -30 deg and a constant-voltage sail at +30 deg: the secular spin change of
  a sail that keeps its angle to the turning Sun line (Toivanen & Janhunen
  2013), against ``d ln|H| / dt = Omega tan(alpha)``.

Prints the tables and writes them (``voltage_control_<cases>.md``) and PNG
figures to the output folder::

    python examples/voltage_control.py [-o results/voltage_control] [--hours 6] [--days 1] [--cases step,gusty,long]
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import esail_jax as es  # noqa: E402
from esail_jax._model import environment  # noqa: E402
from esail_jax._model.constants import AU, MU_SUN  # noqa: E402
from esail_jax._model.model import model_from_config  # noqa: E402

LIGHT = {
    "main_tether.count": 4, "main_tether.length": 1000.0, "main_tether.elements": 2, "aux_tether.enabled": False,
    "remote_unit.mass": 0.3, "attitude.sail_angle_deg": 30.0, "output.progress": False,
    "voltage_control.gain": 200.0, "voltage_control.margin": 0.3, "solver.method": "dopri8",
}
"""The light sail of the tests (tests/test_voltage.py), with the method the page's numbers were measured with."""

HOLD_GAIN = 20.0
"""The law's gain (1/rad) for the hours-long cases: at 200/rad the tethers' oscillation grows over hours."""


def momentum_angle(ds, cfg):
    """The angle (deg) of the angular momentum from the Sun line at each saved time."""
    p = model_from_config(cfg).params
    ref = np.asarray(environment.reference_orbit(ds.time.values, p.sun_distance, MU_SUN, p.gravity)[0]).T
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
    """Hours in gusty wind, constant voltage and the sail-angle law: numbers and the runs."""
    base = es.default_config().replace(**{**LIGHT, "environment.wind_model": "synthetic", "environment.wind_seed": 1,
                                          "voltage_control.gain": HOLD_GAIN,
                                          "output.duration": 3600.0 * hours, "output.save_interval": 300.0})
    runs, numbers = {}, {}
    for name, mode in (("constant voltage", "constant"), ("sail-angle law", "sail_angle")):
        cfg = base.replace(**{"voltage_control.mode": mode})
        ds = es.simulate(cfg)
        alpha_h, _, _ = momentum_angle(ds, cfg)
        runs[name] = (ds, alpha_h)
        numbers[name] = {
            "steps": ds.attrs["num_steps"],
            "min root tension, mN": 1e3 * np.min(ds.tension_main.values),
            "alpha_H at the end - 30, deg": alpha_h[-1] - 30.0,
            "rms(alpha_H - 30), deg": np.sqrt(np.mean((alpha_h - 30.0) ** 2)),
            "max |alpha_n - 30|, deg": np.max(np.abs(np.degrees(ds.sail_angle.values) - 30.0)),
            "max nutation, deg": np.degrees(np.max(ds.nutation_angle.values)),
            "spin rate change, rad/s": ds.spin_rate.values[-1] - ds.spin_rate.values[0],
            "wind speed min..max, km/s": f"{ds.solar_wind_speed.values.min() / 1e3:.0f}..{ds.solar_wind_speed.values.max() / 1e3:.0f}",
        }
    return runs, numbers


LONG_CASES = (("law, +30 deg (spiralling out)", "sail_angle", 30.0), ("law, -30 deg (spiralling in)", "sail_angle", -30.0),
              ("constant voltage, +30 deg", "constant", 30.0))
"""The long-flight runs: name, voltage_control.mode, attitude.sail_angle_deg."""


def long_config(days, mode, angle):
    """The light sail on its orbit for ``days`` in a constant wind, the law at the hold gain."""
    return es.default_config().replace(**{**LIGHT, "voltage_control.gain": HOLD_GAIN, "voltage_control.mode": mode,
                                          "attitude.sail_angle_deg": angle, "output.duration": 86400.0 * days,
                                          "output.save_interval": 1800.0})


def long_numbers(ds, cfg):
    """The secular change of one long run against ``d ln|H| / dt = Omega tan(alpha)``; also the angle of H."""
    alpha_h, h, _ = momentum_angle(ds, cfg)
    t = ds.time.values
    size = np.linalg.norm(h, axis=1)
    rate = np.sqrt(MU_SUN / (cfg["environment.sun_distance_au"] * AU) ** 3)  # the Sun line's turn, rad/s
    predicted = rate * np.tan(np.radians(cfg["attitude.sail_angle_deg"]))  # d ln|H| / dt if the angle is held
    return {
        "steps": ds.attrs["num_steps"],
        "alpha_H at the end - alpha_H(0), deg": alpha_h[-1] - alpha_h[0],
        "rms(alpha_H - alpha_H(0)), deg": np.sqrt(np.mean((alpha_h - alpha_h[0]) ** 2)),
        "d ln|H|/dt fitted, 1/s": np.polyfit(t, np.log(size), 1)[0],
        "Omega tan(alpha), 1/s": predicted,
        "|H| change over the run": size[-1] / size[0] - 1.0,
        "spin rate change over the run": ds.spin_rate.values[-1] / ds.spin_rate.values[0] - 1.0,
        "root tension min..max, mN": f"{1e3 * ds.tension_main.values.min():.2f}..{1e3 * ds.tension_main.values.max():.2f}",
    }, alpha_h, size


def long_case(days):
    """Days on the orbit in a constant wind: the law at +-30 deg and constant voltage at +30 deg."""
    runs, numbers = {}, {}
    for name, mode, angle in LONG_CASES:
        cfg = long_config(days, mode, angle)
        ds = es.simulate(cfg)
        numbers[name], alpha_h, size = long_numbers(ds, cfg)
        runs[name] = (ds, alpha_h, size)
    return runs, numbers


def step_figure(step, alpha_step, out):
    """The step response: sail angle of n and of H, spin rate, voltages."""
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
    _save(fig, out / "voltage_step.png")


def gusty_figure(runs, out):
    """Hours in gusty wind: sail angle of H, spin rate, wind speed."""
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
    _save(fig, out / "voltage_gusty.png")


def long_figure(runs, numbers, out):
    """Days on the orbit: sail angle of H, and |H| against exp(Omega tan(alpha) t)."""
    fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for name, (ds, alpha_h, size) in runs.items():
        t = ds.time.values
        line, = ax[0].plot(t / 86400.0, alpha_h, label=name)
        ax[1].plot(t / 86400.0, 100 * (size / size[0] - 1.0), color=line.get_color())
        if name.startswith("law"):  # the estimate holds for a sail that keeps its angle
            ax[1].plot(t / 86400.0, 100 * np.expm1(numbers[name]["Omega tan(alpha), 1/s"] * t), ":",
                       color=line.get_color())
        ax[2].plot(t / 86400.0, 100 * (ds.spin_rate.values / ds.spin_rate.values[0] - 1.0), color=line.get_color())
    ax[0].set_ylabel("sail angle of H (deg)")
    ax[0].legend(fontsize=8)
    ax[1].set_ylabel("|H| change (%)\n(dotted: exp(Omega tan(alpha) t))")
    ax[2].set_ylabel("spin rate change (%)")
    ax[2].set_xlabel("time (days)")
    fig.suptitle("Secular spin change of a sail holding its angle to the turning Sun line")
    _save(fig, out / "voltage_long.png")


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=120)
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
    parser.add_argument("--days", type=float, default=1.0, help="length of the long-flight case (days)")
    parser.add_argument("--cases", default="step,gusty,long", help="comma-separated: step, gusty, long")
    args = parser.parse_args(argv)
    cases = args.cases.split(",")
    unknown = set(cases) - {"step", "gusty", "long"}
    if unknown:
        parser.error(f"--cases: unknown {sorted(unknown)}; choose from step, gusty, long")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tables = []
    if "step" in cases:
        step, step_numbers, alpha_step = step_case()
        step_figure(step, alpha_step, out)
        tables.append(table("step 30 -> 31 deg", step_numbers))
    if "gusty" in cases:
        runs, numbers = gusty_case(args.hours)
        gusty_figure(runs, out)
        tables.append(table(f"{args.hours:g} h, gusty wind", numbers))
    if "long" in cases:
        runs, numbers = long_case(args.days)
        long_figure(runs, numbers, out)
        tables.append(table(f"{args.days:g} days, constant wind", numbers))
    text = "\n\n".join(tables) + "\n"
    print(text)
    (out / f"voltage_control_{'_'.join(cases)}.md").write_text(text)


if __name__ == "__main__":
    main()
