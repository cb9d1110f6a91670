"""The paper's sail as a linear system: its modes, a Campbell diagram, the tumble's Floquet growth, a stability map.

Everything in docs/modes.md comes from this script:

1. the modes of Table 1's sail (12 x 10 main elements, the aux ring) about
   its spinning equilibrium, grouped into families (what moves, how many);
2. the Campbell diagram against the spin rate, with the near-twice pairs;
3. the tumble: Floquet multipliers of the sail ringing in its collective
   bounce at the swing the paper's nominal-length start gives it (the
   remote units start at the tethers' nominal length), against a run
   from that excited start;
4. a stability map over hub mass x remote-unit mass (12 x 2 elements,
   no ring: the map is 400 Floquet analyses).

    python examples/modes_of_the_sail.py                 # all of it, ~15 min on 2 cores
    python examples/modes_of_the_sail.py --quick         # a 4 x 4 map, no run (~6 min)

Writes ``modes.nc``, ``campbell.nc``, ``floquet.nc``, ``stability.nc`` and
their figures into ``--out`` (default ``modes_results/``), and prints the
tables.
"""

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

import esail_jax as es
from esail_jax import plot as ep


THRESHOLD = 1e-3  # 1/s: e-folding within ~17 min; the excited motion's imperfect return makes ~1e-4


def families(ds):
    """Rows (label, frequency range, count, harmonics) of modes grouped by label and frequency (1e-3)."""
    rows = []
    for label, freq, harm in zip(ds.label.values, ds.frequency.values, ds.harmonic.values):
        if rows and rows[-1][0] == label and freq <= rows[-1][2] * (1 + 1e-3) + 1e-12:
            rows[-1][2] = freq
            rows[-1][3] += 1
            rows[-1][4].add(int(harm))
        else:
            rows.append([label, freq, freq, 1, {int(harm)}])
    return rows


def tilt_growth(run, window):
    """The hub's tilt rate's envelope growth (1/s), fitted where it stands 30x above its start and below 1e-3."""
    t = run.time.values
    w = np.hypot(run.hub_omega_b.values[:, 1], run.hub_omega_b.values[:, 2])
    starts = np.arange(0.0, t[-1] - window, window)
    env = np.array([w[(t >= a) & (t < a + window)].max() for a in starts])
    grow = (env > 30 * env[0]) & (env < 1e-3)
    if grow.sum() < 3:
        return float("nan")
    return float(np.polyfit(starts[grow] + window / 2, np.log(env[grow]), 1)[0])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="modes_results")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--map-only", action="store_true", help="only the stability map (part 4)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    warnings.simplefilter("ignore", es.ModesWarning)
    paper = es.default_config()
    still = paper.replace(**{"environment.thrust": False})

    if not args.map_only:
        the_paper_sail(paper, still, out, args.quick)
    stability(out, args.quick)


def the_paper_sail(paper, still, out, quick):
    """Parts 1-3: the paper's sail's modes, its Campbell diagram, the tumble."""
    # 1. the modes
    t0 = time.perf_counter()
    ds = es.modes(paper)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    ds = es.modes(paper)
    again = time.perf_counter() - t0
    es.write_dataset(ds, out / "modes.nc")
    ep.save(ep.spectrum(ds), out / "spectrum.png")
    print(f"## modes of the paper's sail: {ds.sizes['mode']} (first call {first:.1f} s, again {again:.2f} s)")
    print(f"equilibrium residual {ds.attrs['equilibrium_residual']:.2g}, tangent leak {ds.attrs['tangent_leak']:.1e}")
    print("| what moves | rad/s | period, s | modes | harmonics |\n| --- | --- | --- | --- | --- |")
    for label, lo, hi, count, harm in families(ds):
        if hi > 0.5:
            continue
        rng = f"{lo:.4g}" if hi <= lo * (1 + 1e-4) else f"{lo:.4g}-{hi:.4g}"
        period = f"{2 * np.pi / hi:.4g}" if hi > 0 else "-"
        print(f"| {label} | {rng} | {period} | {count} | {', '.join(map(str, sorted(harm)))} |")
    print(f"fastest: {float(ds.frequency.max()):.4g} rad/s")
    for label in ("hub tilt", "hub spin"):
        for k in np.flatnonzero(ds.label.values == label):
            ep.save(ep.mode_shape(ds, int(k)), out / f"shape_{label.replace(' ', '_')}_{int(k)}.png")
    bounce = int(np.flatnonzero((ds.label.values == "remote-unit bounce") & (ds.harmonic.values == 0))[0])
    ep.save(ep.mode_shape(ds, bounce), out / "shape_bounce.png")

    # 2. Campbell against the spin rate (no thrust: one Jacobian per value)
    t0 = time.perf_counter()
    spins = np.linspace(0.002, 0.008, 4 if quick else 13)
    c = es.campbell(still, "hub.spin_rate", spins, max_frequency=0.3)
    es.write_dataset(c, out / "campbell.nc")
    ep.save(ep.campbell_diagram(c, max_frequency=0.3), out / "campbell.png")
    print(f"\n## Campbell over hub.spin_rate {spins[0]}-{spins[-1]} ({len(spins)} values, {time.perf_counter() - t0:.0f} s)")
    labels = c.label.values
    pairs = {}
    for v, (i, j), r in zip(c.resonance_value.values, c.resonance_modes.values, c.resonance_ratio.values):
        if labels[i].startswith("rigid") or labels[j].startswith("rigid"):
            continue
        pairs.setdefault((labels[i], labels[j]), set()).add(float(v))
    for (a, b), values in sorted(pairs.items()):
        print(f"- {a} at half of {b}: spin rate {', '.join(f'{v:g}' for v in sorted(values))} rad/s")

    # 3. the tumble
    t0 = time.perf_counter()
    fl = es.floquet(still, excite=("remote-unit bounce", "unstretched"))
    es.write_dataset(fl, out / "floquet.nc")
    print(f"\n## Floquet of the bounce at the nominal-length start's swing ({time.perf_counter() - t0:.0f} s)")
    print(f"period {fl.attrs['period']:.4g} s, {fl.attrs['steps']} RK4 steps, {fl.attrs['directions']} directions")
    for label in dict.fromkeys(fl.label.values):
        row = fl.where(fl.label == label, drop=True).isel(multiplier=0)
        print(f"- {label}: |mu| {float(row.magnitude):.4g}, growth {float(row.growth_rate):.3g} 1/s, "
              f"e-folding {float(row.e_folding):.4g} s")
    if not quick:
        run_cfg = still.replace(**{"output.duration": 1500.0, "output.save_interval": 5.0, "output.progress": False})
        t0 = time.perf_counter()
        run = es.simulate(run_cfg, y0=es.excited_state(run_cfg, "remote-unit bounce", "unstretched"))
        rate = tilt_growth(run, 2 * fl.attrs["period"])
        print(f"run from the same start ({time.perf_counter() - t0:.0f} s): hub tilt rate grows at {rate:.3g} 1/s "
              f"(e-folding {1 / rate:.4g} s)")



def stability(out, quick):
    """Part 4: the stability map of the 12 x 2 sail ringing in its bounce at the nominal-length swing."""
    small = es.default_config().replace(**{"main_tether.elements": 2, "aux_tether.enabled": False,
                                           "environment.thrust": False})
    n = 4 if quick else 20
    grid = {"hub.mass": np.geomspace(200.0, 5000.0, n), "remote_unit.mass": np.linspace(0.5, 3.0, n)}
    es.floquet(small, excite=("remote-unit bounce", "unstretched"))  # compiled once before the clock
    t0 = time.perf_counter()
    m = es.stability_map(small, grid, excite=("remote-unit bounce", "unstretched"), threshold=THRESHOLD)
    es.write_dataset(m, out / "stability.nc")
    ep.save(ep.stability_figure(m), out / "stability.png")
    ep.save(ep.stability_figure(m, label="hub tilt"), out / "stability_hub_tilt.png")
    print(f"\n## stability map {n} x {n} (12 x 2, no ring): {time.perf_counter() - t0:.0f} s, "
          f"{int(m.stable.sum())} of {n * n} stable")
    for label in dict.fromkeys(m.fastest.values.ravel()):
        count = int((m.fastest == label).where(~m.stable, False).sum())
        if count:
            print(f"- fastest growing is {label} at {count} points")
    tilt = m.growth_rate.sel(label="hub tilt")
    print(f"hub tilt grows (> {THRESHOLD:g} 1/s) at {int((tilt > THRESHOLD).sum())} points, fastest "
          f"{float(tilt.max()):.3g} 1/s")
    for value in m["hub.mass"].values[:: max(1, n // 5)]:
        row = tilt.sel({"hub.mass": value})
        bad = m["remote_unit.mass"].values[row.values > THRESHOLD]
        span = f"{bad.min():.2f}-{bad.max():.2f} kg" if bad.size else "none"
        print(f"  hub {value:.0f} kg: tilt grows for remote units of {span}")


if __name__ == "__main__":
    main()
