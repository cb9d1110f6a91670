"""The accuracy matrix: every example case at the default solver settings against a tight reference.

Each case is an example TOML (``examples/*.toml``) with its ``[solver]`` method and tolerances
removed, so that it runs at the defaults (``solver.method = "auto"``, tolerances unset:
``config.solver_choice``), plus the unstretched starts of the paper's default case and of the
10 m hub-control case on 4 tethers. Runs are ``min(duration, 10 h)`` long (:data:`SPAN`: shorter).

The reference is Dopri8 at ``r = min(1e-11, rtol / 100)`` (= atol; ``rtol`` the case's own), and a
second one at ``10 r`` finds the case's chaos horizon (where the run parts from the first by more
than the contract before its end): the last save before the two part by more than :data:`PART`
(1e-4) of a series' swing over the run. Beyond it the model amplifies any
difference, and a run looser than the references parts from them a little before it.

Per case it reports, for the saved series (spin rate, hub spin rate, mean coning, nutation, root
tensions, thrust), each difference from the reference as a fraction of the series' swing in the
reference over the run (of :data:`STEADY` of its size where it is steady): the worst up to the horizon, and the last save before the run parts by
:data:`CONTRACT` (1e-3); after the horizon, the worst difference of a series' mean there as a
fraction of its swing there; the steps and wall time of the run and of the reference. Runs are
kept in ``results/accuracy/`` and reused while their resolved config (and the method and
tolerances the code resolves it to) is unchanged; the table is written to ``results/accuracy.md``.

    python benchmarks/accuracy.py                       # every case
    python benchmarks/accuracy.py --cases sail_angle_30 control_hub_10m
"""

import argparse
import platform
import time
from datetime import date
from pathlib import Path

import numpy as np
import xarray as xr

import esail_jax as es
from esail_jax.config import solver_choice
from esail_jax._io.results import write_dataset

from _table import write_table
from bench_core import SERIES

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TEN_HOURS = 36000.0

EXTRA = {
    "paper_default_unstretched": (None, {"initial.state": "unstretched", "output.duration": 1200.0,
                                         "output.save_interval": 5.0}),
    "control_hub_10m_unstretched": ("control_hub_10m", {"initial.state": "unstretched", "main_tether.count": 4}),
}
"""Cases beyond the example files: name -> (example stem or None for the default config, changes)."""

CONTRACT = 1e-3
"""The accuracy contract: each saved series within this fraction of its swing of the reference."""

SPAN = {"deployment_1km_10km": 21600.0}
"""Cases run shorter than 10 h: the deployment through the reels' stop at 5 h and 1 h of the ringing
after it (its references at 1e-13 and 1e-12 over 10 h would take most of an hour here)."""

PART = 1e-4
"""Two references parting by more than this fraction of a series' swing (a tenth of the contract) mark the chaos horizon."""


def cases():
    """Every case name: the example stems, then :data:`EXTRA`."""
    return [p.stem for p in sorted(EXAMPLES.glob("*.toml"))] + list(EXTRA)


def case_config(name):
    """The case at the default solver settings, at most 10 h long."""
    stem, changes = EXTRA.get(name, (name, {}))
    cfg = es.default_config() if stem is None else es.load_config(EXAMPLES / f"{stem}.toml")
    cfg = cfg.replace(**{"solver.method": "auto", "solver.rtol": None, "solver.atol": None,
                         "output.progress": False, **changes})
    return cfg.replace(**{"output.duration": min(cfg.output.duration, SPAN.get(name, TEN_HOURS))})


def obtain(cfg, path):
    """The run of ``cfg``: loaded from ``path`` (or a file of the store holding the same config), else run and written."""
    for other in [path, *sorted(path.parent.glob("*.nc"))]:
        if not other.exists():
            continue
        with xr.open_dataset(other, engine="h5netcdf") as ds:
            if ds.attrs.get("config") == cfg.to_toml() and _resolved(ds.attrs) == _resolved(solver_choice(cfg)._asdict()):
                return ds.load()
    ds = es.simulate(cfg)
    if ds.attrs["status"] != "ok":
        raise SystemExit(f"{path.stem}: {ds.attrs['status']}: {ds.attrs['message']}")
    write_dataset(ds, path)
    return ds


def _resolved(info):
    """The method and tolerances a run used (an unset tolerance in its config is resolved by the code)."""
    return tuple(info.get(k) for k in ("method", "rtol", "atol"))


STEADY = 1e-3
"""A series whose swing is below this fraction of its size is steady and compared with that
fraction of its size instead (so it must hold 1e-6 of itself); an angle's size counts as at
least :data:`ANGLE_SIZE`."""

ANGLE_SIZE = 1e-6
"""rad: below this an angle series (coning, nutation) is zero for any purpose (0.2 arcsec)."""


def _scale(name, ref):
    """The denominator of a series' differences: its swing in ``ref``, or :data:`STEADY` of its size."""
    size = float(np.abs(ref).max())
    if name in ("coning_angle_mean", "nutation_angle"):
        size = max(size, ANGLE_SIZE)
    return max(float(np.ptp(ref, axis=0).max()), STEADY * size, 1e-300)


def _gaps(run, ref):
    """{series: (time,) its worst difference at each save as a fraction of its :func:`_scale` in ``ref``}."""
    return {n: np.abs(ref[n].values - run[n].values).reshape(ref.time.size, -1).max(axis=1) / _scale(n, ref[n].values)
            for n in SERIES}


def _gap(run, ref):
    """(time,) the worst of :func:`_gaps` at each save."""
    return np.max(np.stack(list(_gaps(run, ref).values())), axis=0)


def holds(run, ref, level):
    """The last saved time (s) before ``run`` parts from ``ref`` by more than ``level`` of a series' swing (the end if never)."""
    t = ref.time.values
    over = np.flatnonzero(_gap(run, ref) > level)
    return float(t[-1]) if over.size == 0 else float(t[max(over[0] - 1, 0)])


def horizon(ref, looser):
    """The chaos horizon (s): the last save before two references part by more than :data:`PART`."""
    return holds(looser, ref, PART)


def compare(run, ref, until):
    """(worst error / swing and its series up to ``until`` s, (series, worst mean error / swing) after it or None)."""
    t = run.time.values
    upto = {n: float(g[t <= until].max()) for n, g in _gaps(run, ref).items()}
    worst = max(upto, key=upto.get)
    after = None
    keep = t > until
    if keep.sum() > 1:
        means = {n: float(np.max(np.abs(run[n].values[keep].mean(axis=0) - ref[n].values[keep].mean(axis=0)))
                          / _scale(n, ref[n].values[keep])) for n in SERIES}
        after = max(means.items(), key=lambda kv: kv[1])
    return upto[worst], worst, after


def reference(cfg, rtol):
    """``cfg`` with Dopri8 at ``rtol`` = atol."""
    return cfg.replace(**{"solver.method": "dopri8", "solver.rtol": rtol, "solver.atol": rtol})


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=None, help="case names (default: every case)")
    ap.add_argument("--store", default="results/accuracy")
    ap.add_argument("--out", default="results/accuracy.md")
    args = ap.parse_args()
    store = Path(args.store)
    store.mkdir(parents=True, exist_ok=True)
    names = args.cases or cases()
    lines = [
        f"Accuracy matrix, {date.today().isoformat()}, {platform.machine()} {platform.processor() or ''}".rstrip()
        + ", reference Dopri8 at rtol = atol = min(1e-11, rtol / 100)",
        "",
        "| case | method, rtol (auto) | simulated (s) | chaos horizon (s) | worst error / swing to the horizon (series) "
        "| within 1e-3 until (s) | after the horizon: worst error of a mean / swing (series) | steps | wall (s) | reference (rtol) steps, wall (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in names:
        cfg = case_config(name)
        choice = solver_choice(cfg)
        r = min(1e-11, choice.rtol / 100)  # the looser reference (10 r) stays 10x tighter than the run
        t0 = time.perf_counter()
        run = obtain(cfg, store / f"{name}.nc")
        ref = obtain(reference(cfg, r), store / f"{name}.reference.nc")
        held, end = holds(run, ref, CONTRACT), float(run.time.values[-1])
        # the second reference only where the run parts from the first: else no horizon is within the run
        until = end if held >= end else horizon(ref, obtain(reference(cfg, 10 * r), store / f"{name}.looser.nc"))
        worst, series, after = compare(run, ref, until)
        after_text = "-" if after is None else f"{after[1]:.1e} ({after[0]})"
        lines.append(
            f"| {name} | {choice.method}, {choice.rtol:g} | {cfg.output.duration:g} | {until:g} "
            f"| {worst:.1e} ({series}) | {held:g} | {after_text} | {run.attrs['num_steps']} | {run.attrs['wall_time']:.1f} "
            f"| ({r:g}) {ref.attrs['num_steps']}, {ref.attrs['wall_time']:.1f} |")
        print(lines[-1], f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
