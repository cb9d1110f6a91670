"""The aux ring's role: the paper's sail with one main tether cut at half its length after 1 h, with and
without the ring (examples/cut_tether_ring.toml, examples/cut_tether_no_ring.toml; docs/faults.md).

    python examples/cut_tether_study.py            # runs both, then the table: the run without the ring
                                                   # takes ~6 min on 2 cores, the one with it over 1.5 h
                                                   # (the hub tumbles: ~1 500 steps per simulated second)
    python examples/cut_tether_study.py --table    # the table and figure from the result files alone

Writes cut_study/ring.nc, cut_study/no_ring.nc and cut_study/cut_tether.png, and prints the numbers of
docs/faults.md.
"""

import argparse
from pathlib import Path

import numpy as np

import esail_jax as es

HERE = Path(__file__).parent
OUT = Path("cut_study")
CASES = {"ring": HERE / "cut_tether_ring.toml", "no_ring": HERE / "cut_tether_no_ring.toml"}


def run(name):
    ds = es.simulate(es.load_config(CASES[name]), progress=True)
    es.write_dataset(ds, OUT / f"{name}.nc")
    return ds


def recovery(ds, t_cut, quantity, fraction=0.1):
    """The last time (s after the cut) ``quantity`` is further than ``fraction`` of its largest departure
    from its final 30-minute mean, and that mean."""
    t, v = ds.time.values, quantity
    late = t >= t[-1] - 1800.0
    settled = float(np.mean(v[late]))
    after = t >= t_cut
    off = np.abs(v[after] - settled)
    out = np.nonzero(off > fraction * np.max(off))[0]
    return (float(t[after][out[-1]] - t_cut) if out.size else 0.0), settled


def table(runs, t_cut=3600.0):
    for name, ds in runs.items():
        t = ds.time.values
        before = (t > t_cut - 600.0) & (t < t_cut)
        after = t >= t_cut
        ru = ds.remote_unit_distance.values[:, 0]
        nut = np.degrees(ds.nutation_angle.values)
        print(f"== {name}: {ds.attrs['num_steps']} steps ({ds.attrs['num_rejected_steps']} rejected), "
              f"{ds.attrs['wall_time']:.0f} s wall")
        print(f"  cut unit's distance from the hub: {ru[before].mean():.1f} m before, "
              f"{ru[after].min():.1f}-{ru[after].max():.1f} m after, {ru[-1]:.1f} m at the end")
        print(f"  nutation: {nut[before].max():.4f} deg before, largest after {nut[after].max():.4f} deg "
              f"at t = {t[after][np.argmax(nut[after])]:.0f} s, {nut[-1]:.4f} deg at the end")
        for label, series in (("spin rate w_t", ds.spin_rate.values), ("hub spin", ds.hub_spin_rate.values)):
            settle, mean = recovery(ds, t_cut, series)
            print(f"  {label}: {series[before].mean():.6g} rad/s before, settles to {mean:.6g} rad/s "
                  f"(within 10 % of its swing {settle:.0f} s after the cut)")
        thrust = ds.thrust_b.values[:, 0]
        print(f"  thrust along Xb: {thrust[before].mean():.5g} N before, {thrust[after].mean():.5g} N after "
              f"({100 * (1 - thrust[after].mean() / thrust[before].mean()):.2f} % less)")
        coning = np.degrees(ds.coning_angle.values[:, 0])
        print(f"  cut tether's coning: {coning[before].mean():.3f} deg before, "
              f"{coning[after].min():.3f}..{coning[after].max():.3f} deg after")


def figure(runs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for name, ds in runs.items():
        t = ds.time.values / 3600.0
        axes[0, 0].plot(t, ds.remote_unit_distance.values[:, 0] / 1e3, label=name)
        axes[0, 1].plot(t, np.degrees(ds.nutation_angle.values), label=name)
        axes[1, 0].plot(t, ds.spin_rate.values, label=name)
        axes[1, 1].plot(t, ds.tension_main_max.values[:, 6], label=name)
    for ax, title in zip(axes.ravel(), ("cut unit's distance from the hub (km)", "nutation (deg)",
                                        "sail spin rate w_t (rad/s)", "largest tension, opposite tether (N)")):
        ax.set_title(title)
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.legend()
    for ax in axes[1]:
        ax.set_xlabel("time (h)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--table", action="store_true", help="read the result files instead of running")
    args = parser.parse_args()
    OUT.mkdir(exist_ok=True)
    if args.table:
        import xarray as xr

        runs = {name: xr.open_dataset(OUT / f"{name}.nc") for name in CASES}
    else:
        runs = {name: run(name) for name in CASES}
    table(runs)
    figure(runs, OUT / "cut_tether.png")
    print(f"wrote {OUT / 'cut_tether.png'}")


if __name__ == "__main__":
    main()
