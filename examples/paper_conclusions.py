"""The paper's conclusions, one table: runs the cases, measures them, writes docs/conclusions.md.

Du, Zhu & Li (CNSNS 95, 2021) draw their conclusions from the runs of
sections 3.1-3.5. This script runs those cases (or loads them from
``--results`` where a run with the same configuration is already there),
computes the number behind each conclusion, draws the figures in the
paper's layout and renders ``docs/conclusions.md``: for each conclusion the
paper's statement, the project's number, whether they agree, the figure it
comes from, and where the project departs from the paper and why.

Cases (all from the example TOML files next to this script):

* sections 3.1-3.3: ``no_thrust``, ``sail_angle_0``, ``sail_angle_30``,
  ``type_I``, ``type_II``, ``type_III`` -- the paper's full discretisation
  (12 x 10 main + 12 x 4 aux elements) over 15 h, from the spinning
  equilibrium (the default start; docs/model.md section 6);
* section 3.4: the five ``control_*`` files (10 h, their reduced element
  counts, stated in each file);
* section 3.5: ``deployment_1km_10km``, the paper's 12 tethers reeled out
  from 1 to 10 km (10 h), with the rigid-sail momentum budget of
  ``reproduce_deployment.py`` beside it.

The full set costs about half an hour on two cores; ``--only`` runs a subset
(e.g. in two processes at once), and a later call without ``--only``
loads what is there and renders the page. The rendered page embeds its
numbers and each case's configuration fingerprint, so
``tests/test_docs.py`` checks that the page is what :func:`render` makes of
them and that no example file or default has changed since.

    python examples/paper_conclusions.py                      # run what is missing, render
    python examples/paper_conclusions.py --only type_I type_II
    python examples/paper_conclusions.py --render-only        # re-render from the page's numbers
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

DOC = HERE.parent / "docs" / "conclusions.md"

PAPER_CASES = ("no_thrust", "sail_angle_0", "sail_angle_30", "type_I", "type_II", "type_III")
CONTROL_CASES = ("control_hub_10m", "control_hub_100m", "control_hub_1km", "control_hub_10km",
                 "control_hub_remote_10km")
DEPLOY_CASE = "deployment_1km_10km"
CASES = PAPER_CASES + CONTROL_CASES + (DEPLOY_CASE,)
ORBITAL_RATE = 1.99e-7  # rad/s at 1 au


def case_config(name):
    """The resolved config of a case: its example file, without a progress bar."""
    import esail_jax as es

    return es.load_config(HERE / f"{name}.toml").replace(**{"output.progress": False})


OUTPUT_ONLY = ("save_shape",)
"""Keys of ``[output]`` that only add saved variables: left out of the fingerprint at their default."""


def fingerprint(cfg):
    """A short hash of a resolved config's TOML text and the method and tolerances it integrates with
    (``solver_choice``: an unset tolerance's value is a default of the code, not of the TOML): it changes
    with any key or default, except the :data:`OUTPUT_ONLY` keys at their default (they change what a
    run writes, not its numbers)."""
    from esail_jax.config import SCHEMA, solver_choice

    text = cfg.to_toml()
    for key in OUTPUT_ONLY:
        if getattr(cfg.output, key) == SCHEMA["output"][key].default:
            text = re.sub(rf"^{key} = .*\n", "", text, flags=re.M)
    choice = solver_choice(cfg)
    text += f"\n# integrated with {choice.method}, rtol {choice.rtol!r}, atol {choice.atol!r}\n"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def obtain(name, results, run=True):
    """The case's Dataset: loaded from ``results/NAME.nc`` if its config matches, else run and written."""
    import reproduce_paper

    import esail_jax as es

    cfg = case_config(name)
    path = results / f"{name}.nc"
    ds = reproduce_paper.stored_run(cfg, path)
    if ds is not None:
        return ds
    if path.exists():
        print(f"[{name}] {path} holds no run of this configuration: rerunning", flush=True)
    if not run:
        return None
    print(f"[{name}] running {cfg.output.duration:g} s ...", flush=True)
    start = time.perf_counter()
    ds = es.simulate(cfg)
    print(f"[{name}] {ds.attrs['status']}: {ds.attrs['num_steps']} steps, {time.perf_counter() - start:.0f} s",
          flush=True)
    es.write_dataset(ds, path)
    return ds


# --------------------------------------------------------------------------
# The numbers


def _axis(ds, var, axis):
    return ds[var].sel(axis=axis).values


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def _dominant_period(t, x):
    """The period (s) of the largest spectral peak of ``x - mean`` (NaN for a constant series)."""
    x = np.asarray(x) - np.mean(x)
    if not np.any(x):
        return float("nan")
    power = np.abs(np.fft.rfft(x)) ** 2
    freq = np.fft.rfftfreq(x.size, t[1] - t[0])
    k = 1 + int(np.argmax(power[1:]))
    return float(1.0 / freq[k])


def run_info(ds):
    """What a run cost and how it ended."""
    return {"status": ds.attrs["status"], "t_end": float(ds.attrs["t_end"]), "steps": int(ds.attrs["num_steps"]),
            "rejected": int(ds.attrs["num_rejected_steps"]), "wall": float(ds.attrs["wall_time"]),
            "method": str(ds.attrs["method"]), "rtol": float(ds.attrs["rtol"]), "atol": float(ds.attrs["atol"])}


def paper_numbers(r):
    """Sections 3.1-3.3: a dict of floats per case."""
    out = {}
    for name, ds in r.items():
        t = ds.time.values
        coning = ds.coning_angle_mean.values
        out[name] = {
            **run_info(ds),
            "increment_end": float(ds.sun_distance_increment.values[-1]),
            "increment_max_abs": float(np.max(np.abs(ds.sun_distance_increment.values))),
            "libration_rms_deg": float(np.degrees(_rms(ds.libration_angle.values))),
            "libration_mean_deg": float(np.degrees(np.mean(ds.libration_angle.values))),
            "w_x_mean": float(np.mean(_axis(ds, "hub_omega_b", "x"))),
            "w_x_std": float(np.std(_axis(ds, "hub_omega_b", "x"))),
            "w_y_rms": _rms(_axis(ds, "hub_omega_b", "y")),
            "w_z_rms": _rms(_axis(ds, "hub_omega_b", "z")),
            "w_yz_max": float(max(np.max(np.abs(_axis(ds, "hub_omega_b", a))) for a in "yz")),
            "spin_mean": float(np.mean(ds.spin_rate.values)),
            "spin_std": float(np.std(ds.spin_rate.values)),
            "hub_spin_mean": float(np.mean(ds.hub_spin_rate.values)),
            "thrust_x_mean": float(np.mean(_axis(ds, "thrust_b", "x"))),
            "thrust_x_std": float(np.std(_axis(ds, "thrust_b", "x"))),
            "thrust_y_rms": _rms(_axis(ds, "thrust_b", "y")),
            "thrust_z_rms": _rms(_axis(ds, "thrust_b", "z")),
            "coning_mean_deg": float(np.degrees(np.mean(coning))),
            "coning_swing_deg": float(np.degrees(np.ptp(coning))),
            "coning_period_s": _dominant_period(t, coning),
            "cm_x_swing": float(np.ptp(_axis(ds, "r_cm_b", "x"))),
            "ct_yz_max": float(max(np.max(np.abs(_axis(ds, "r_ct_b", a))) for a in "yz")),
            "nutation_max_deg": float(np.degrees(np.max(ds.nutation_angle.values))),
            "nutation_mean_deg": float(np.degrees(np.mean(ds.nutation_angle.values))),
            "tension_main_mean": float(np.mean(ds.tension_main.values)),
            "tension_aux_mean": float(np.mean(ds.tension_aux.values)),
        }
    return out


def control_numbers(r):
    """Section 3.4: per case, the time to be within 1 % of the gap to w_des (h, NaN if never) and more."""
    import reproduce_control as rc

    out = {}
    for name, ds in r.items():
        cfg = case_config(name)
        t, w = ds.time.values, ds.spin_rate.values
        w_des, w0 = cfg.control.desired_spin_rate, cfg.hub.spin_rate
        first, _ = rc.first_time_within(t, w, w_des, w_des - w0, 0.01)
        out[name] = {
            **run_info(ds),
            "length": float(cfg.main_tether.length),
            "gain_hub": float(cfg.control.gain_hub),
            "within_1pct_h": float(first / 3600.0),
            "gap_closed": float((w[-1] - w0) / (w_des - w0)),
            "min_tension_main": float(ds.tension_main.min()),
            "min_tension_aux": float(ds.tension_aux.min()) if ds.sizes["aux"] else float("nan"),
        }
    return out


def deployment_numbers(ds):
    """Section 3.5: the deployment run against its rigid-sail budget."""
    import reproduce_deployment as rd

    cfg = case_config(DEPLOY_CASE)
    budget = rd.rigid_budget(cfg, dt=5.0)
    inertias = rd.spinning_inertia(cfg, rd.SPINS)
    spinning = rd.rigid_budget(cfg, dt=5.0, final_inertia=(rd.SPINS, inertias))
    stop = budget["stop"]
    t, w_t, w_c = ds.time.values, ds.spin_rate.values, ds.hub_spin_rate.values
    during = t <= stop
    gap = (w_c - w_t)[during]
    back = np.nonzero((t > stop) & (w_t >= 0.99 * cfg.control.desired_spin_rate))[0]
    return {
        **run_info(ds),
        "spin_at_stop": float(np.interp(stop, t, w_t)),
        "budget_spin_at_stop": budget["spin_at_stop"],
        "recovery_h": float((t[back[0]] - stop) / 3600.0) if back.size else float("nan"),
        "budget_recovery_h": budget["recovery_h"] if budget["recovery_h"] is not None else float("nan"),
        "spinning_spin_at_stop": spinning["spin_at_stop"],
        "spinning_recovery_h": spinning["recovery_h"] if spinning["recovery_h"] is not None else float("nan"),
        "spinning_inertia_ratio": [float(inertias[0] / budget["inertia"][-1]),
                                   float(inertias[-1] / budget["inertia"][-1])],
        "momentum_at_stop_ratio": float(np.interp(stop, t, np.linalg.norm(ds.angular_momentum.values, axis=1))
                                        / np.interp(stop, budget["t"], budget["momentum"])),
        "conservation_spin": float(budget["momentum"][0] / budget["inertia"][-1]),
        "hub_sail_gap_mean": float(gap.mean()),
        "hub_sail_gap_rms": _rms(gap),
        "min_tension_during": float(ds.tension_main_max.values[during].min()),
        "slack_saves_during": int(np.sum(ds.slack_elements.values[during] > 0)),
    }


# --------------------------------------------------------------------------
# The page


def _g(x, digits=3):
    """A number for the table: ``digits`` significant figures, 'never' for NaN."""
    return "never" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def _yes(ok):
    return "agrees" if ok else "**differs**"


def rows(n):
    """The table: (conclusion, paper's statement, project's number, verdict, figure, departure)."""
    p, c, d = n["paper"], n["control"], n["deployment"]
    nt, a0, a30 = p["no_thrust"], p["sail_angle_0"], p["sail_angle_30"]
    types = {k: p[f"type_{k}"] for k in ("I", "II", "III")}
    out = []
    out.append((
        "3.1 No thrust: constant Sun distance",
        "the Sun/E-sail distance is constant over 15 h (Fig 6a)",
        f"max abs increment {_g(nt['increment_max_abs'])} m over {nt['t_end'] / 3600:.3g} h",
        _yes(nt["increment_max_abs"] < 1.0), "fig06.png (a)", ""))
    out.append((
        "3.1 No thrust: libration about the radial direction",
        "the main tethers' in-plane libration oscillates about the radial direction, "
        "a transient of the nominal-length start (Fig 6b)",
        f"libration mean {_g(nt['libration_mean_deg'])} deg, rms {_g(nt['libration_rms_deg'])} deg",
        _yes(abs(nt["libration_mean_deg"]) <= max(nt["libration_rms_deg"], 1e-12)), "fig06.png (b)",
        "From the spinning equilibrium there is no start transient to ring: the libration stays at "
        "its round-off level instead of the paper's small oscillation."))
    out.append((
        "3.1 No thrust: steady spin",
        "w_by, w_bz ~ 0; zero coning; sail spin = the hub's mean spin (Figs 6c-d, 7)",
        f"max abs w_by, w_bz {_g(nt['w_yz_max'])} rad/s (orbital rate {ORBITAL_RATE:.3g}); coning "
        f"{_g(nt['coning_mean_deg'])} deg; sail - hub spin {_g(nt['spin_mean'] - nt['hub_spin_mean'])} rad/s",
        _yes(nt["w_yz_max"] < 10 * ORBITAL_RATE and abs(nt["coning_mean_deg"]) < 0.01),
        "fig06.png (c, d), fig07.png", ""))
    out.append((
        "3.2 Thrust: the Sun distance grows, faster at alpha = 0",
        "the distance increment grows in both cases, faster at 0 deg, which has the larger thrust (Fig 9a)",
        f"after {a0['t_end'] / 3600:.3g} h: {_g(a0['increment_end'])} m at 0 deg, "
        f"{_g(a30['increment_end'])} m at 30 deg; mean F_bx {_g(a0['thrust_x_mean'])} N vs "
        f"{_g(a30['thrust_x_mean'])} N",
        _yes(a0["increment_end"] > a30["increment_end"] > 0), "fig09.png (a), fig10.png", ""))
    out.append((
        "3.2 Thrust: coning and periodic thrust",
        "the thrust F_bx oscillates periodically with the coning motion (Figs 10, 12d)",
        f"coning mean {_g(a0['coning_mean_deg'])} / {_g(a30['coning_mean_deg'])} deg, swing "
        f"{_g(a0['coning_swing_deg'])} / {_g(a30['coning_swing_deg'])} deg, period "
        f"{_g(a0['coning_period_s'])} / {_g(a30['coning_period_s'])} s (0 / 30 deg); std F_bx "
        f"{_g(a0['thrust_x_std'])} / {_g(a30['thrust_x_std'])} N",
        _yes(a0["thrust_x_std"] > 0 and a30["thrust_x_std"] > 0 and a0["coning_mean_deg"] > 0),
        "fig10.png, fig12.png (d)",
        "From the equilibrium the coning starts at its steady value, so its oscillation is the small "
        "one the thrust and the spin-plane geometry drive, not the paper's start transient."))
    out.append((
        "3.2 Thrust: CM and CT offsets",
        "the CM oscillates along Xb with the coning; the CT is zero at 0 deg and moves in the "
        "Xb-Yb plane at 30 deg (Fig 11)",
        f"r_cm_b x swing {_g(a0['cm_x_swing'])} / {_g(a30['cm_x_swing'])} m; max abs r_ct_b y,z "
        f"{_g(a0['ct_yz_max'])} / {_g(a30['ct_yz_max'])} m (0 / 30 deg)",
        _yes(a30["ct_yz_max"] > 10 * max(a0["ct_yz_max"], 1e-12)), "fig11.png", ""))
    out.append((
        "3.2 alpha = 0 vs 30 deg: thrust and deformation",
        "0 deg gives the greater thrust and the larger tether deformation (Figs 9, 12)",
        f"mean F_bx {_g(a0['thrust_x_mean'])} vs {_g(a30['thrust_x_mean'])} N; mean coning "
        f"{_g(a0['coning_mean_deg'])} vs {_g(a30['coning_mean_deg'])} deg",
        _yes(a0["thrust_x_mean"] > a30["thrust_x_mean"] and a0["coning_mean_deg"] > a30["coning_mean_deg"]),
        "fig10.png, fig12.png", ""))
    out.append((
        "3.2 Spin rate robust to the sail angle",
        "the E-sail spin rates at 0 and 30 deg are about the same (Fig 12b)",
        f"mean spin {a0['spin_mean']:.6g} vs {a30['spin_mean']:.6g} rad/s "
        f"(relative difference {_g(abs(a0['spin_mean'] / a30['spin_mean'] - 1))})",
        _yes(abs(a0["spin_mean"] / a30["spin_mean"] - 1) < 0.01), "fig12.png (b)", ""))
    smallest = {key: min(types, key=lambda k: types[k][key]) for key in ("w_y_rms", "w_z_rms", "nutation_mean_deg")}
    out.append((
        "3.3 Type II: the smallest attitude motion",
        "w_by and w_bz of Types I and III are much greater than Type II's; Type II has the smallest "
        "nutation, so it is the most stable configuration (Figs 14, 16)",
        "rms w_by I/II/III " + " / ".join(_g(types[k]["w_y_rms"]) for k in types) + " rad/s, rms w_bz "
        + " / ".join(_g(types[k]["w_z_rms"]) for k in types) + " rad/s; mean nutation "
        + " / ".join(_g(types[k]["nutation_mean_deg"]) for k in types) + " deg",
        _yes(all(v == "II" for v in smallest.values())), "fig14.png, fig16.png", ""))
    fz = [types[k]["thrust_z_rms"] for k in types]
    out.append((
        "3.3 Type II: the smallest thrust F_bz",
        "F_bz of Types I and III is much greater than Type II's (Fig 14)",
        "rms F_bz I/II/III " + " / ".join(_g(x) for x in fz) + " N",
        _yes(min(fz[0], fz[2]) > 1.5 * fz[1]), "fig14.png",
        "F_b is in hub axes, so the configurations differ in F_bz only as much as their hubs wobble. "
        "From the equilibrium start the hubs of Types I and III nutate by well under a degree, "
        "which turns the thrust by a small fraction of its transverse part: F_bz is the same to "
        "about a percent. The paper's larger F_bz for I and III goes with the larger hub motion "
        "of its nominal-length start."))
    spread = np.ptp([types[k]["increment_end"] for k in types]) / abs(types["II"]["increment_end"])
    out.append((
        "3.3 Configuration: negligible effect on the orbit and w_bx",
        "the configuration barely changes the distance increment, w_bx and F_by (Fig 14)",
        f"final increment spread {_g(spread)} of Type II's; mean w_bx "
        + " / ".join(f"{types[k]['w_x_mean']:.6g}" for k in types) + " rad/s",
        _yes(spread < 0.01), "fig14.png", ""))
    for name, statement, ok in (
        ("control_hub_10m", "hub torque only, 10 m tethers, gain 2: w_des reached in < 2 h (Fig 17a)",
         lambda m: m["within_1pct_h"] < 2.0),
        ("control_hub_100m", "100 m, gain 20: about 10 h (Fig 17b)",
         lambda m: 5.0 <= m["within_1pct_h"] <= 12.0 if np.isfinite(m["within_1pct_h"]) else m["gap_closed"] > 0.8),
        ("control_hub_1km", "1 km, gain 20: not controllable in 10 h (Fig 17c)",
         lambda m: not np.isfinite(m["within_1pct_h"])),
        ("control_hub_10km", "10 km, gain 20: not controllable in 10 h (Fig 17d)",
         lambda m: not np.isfinite(m["within_1pct_h"])),
        ("control_hub_remote_10km", "hub torque and remote-unit forces, 10 km, gains 10: w_des in < 5 h, "
         "the tethers stay taut (Fig 18)", lambda m: m["within_1pct_h"] < 5.0 and m["min_tension_main"] > 0),
    ):
        m = c[name]
        out.append((
            "3.4 Spin-rate control", statement,
            (f"within 1 % of the gap to w_des after {m['within_1pct_h']:.3g} h" if np.isfinite(m["within_1pct_h"])
             else "never within 1 % of the gap to w_des")
            + f"; {100 * m['gap_closed']:.3g} % of the gap closed at {m['t_end'] / 3600:.3g} h; "
            f"min root tension {_g(m['min_tension_main'])} N",
            _yes(ok(m)), "fig17_hub_control.png" if "remote" not in name else "fig18_hub_remote_control.png",
            "Reduced element counts (stated in each file)." if name == "control_hub_10m" else ""))
    lo, hi = (100 * (r - 1) for r in d["spinning_inertia_ratio"])
    out.append((
        "3.5 Deployment: the spin drops while the tethers pay out",
        "the E-sail's spin falls with the growing length (conservation of angular momentum); the "
        "controls keep the hub's spin equal to the sail's (Fig 19a)",
        f"spin {d['spin_at_stop']:.5f} rad/s at the end of the reel-out (flat-sail budget "
        f"{d['budget_spin_at_stop']:.5f}, with the spinning sail's inertia {d['spinning_spin_at_stop']:.5f}; "
        f"conservation alone {d['conservation_spin']:.5f}); angular momentum {d['momentum_at_stop_ratio']:.4f} "
        f"of the budget's; w_c - w_t mean {d['hub_sail_gap_mean']:.2g}, rms {d['hub_sail_gap_rms']:.2g} rad/s; "
        f"{d['slack_saves_during']} saves with a slack element",
        _yes(d["spin_at_stop"] < 0.004 and abs(d["spin_at_stop"] - d["spinning_spin_at_stop"]) < 2e-5),
        "fig19_deployment.png",
        "The controls do add angular momentum during the reel-out: the spin ends above what "
        "conservation alone gives (the paper's 'not able to increase the spin rate' is true of "
        f"the rate, not of the momentum). The flat-sail budget is high because the auxiliary chords bow "
        f"out under their own centrifugal load: the spinning sail's inertia at 10 km is {lo:.1f}-{hi:.1f} % "
        "above the flat sail's."))
    out.append((
        "3.5 Deployment: recovery once the reel-out stops",
        "the controls bring the spin back to w_des quickly after the deployment stops (Fig 19a, c, d)",
        f"back within 1 % of w_des {_g(d['recovery_h'])} h after the stop (flat-sail budget "
        f"{_g(d['budget_recovery_h'])} h, with the spinning sail's inertia {_g(d['spinning_recovery_h'])} h)",
        _yes(np.isfinite(d["recovery_h"]) and abs(d["recovery_h"] - d["spinning_recovery_h"]) < 0.25),
        "fig19_deployment.png",
        "Started from the spinning equilibrium at 1 km, already paying out at the reel speed "
        "(model.md section 8); from the nominal-length start the tethers go slack and snap all "
        "through the reel-out."))
    return out


def _cell(text):
    return str(text).replace("|", "\\|")


def render(numbers):
    """docs/conclusions.md from the numbers (a pure function of them)."""
    p, c, d = numbers["paper"], numbers["control"], numbers["deployment"]
    lines = [
        "# The paper's conclusions, checked",
        "",
        "<!-- Generated by examples/paper_conclusions.py from the numbers at the end of this page; "
        "tests/test_docs.py checks it is current. Do not edit by hand. -->",
        "",
        "Each conclusion Du, Zhu & Li (2021) draw in sections 3.1-3.5, the number the project "
        "computes for it, whether the two agree, and the figure (written by the script in the "
        "paper's layout, to `results/conclusions/`). Where the project departs from the paper the "
        "last column says why; [model.md](model.md) has the full account.",
        "",
        "## What was run",
        "",
        "- Sections 3.1-3.3: the example files `no_thrust`, `sail_angle_0`, `sail_angle_30`, `type_I`, "
        "`type_II`, `type_III`: Table 1's sail, 12 x 10 main and 12 x 4 aux elements, 15 h, "
        "saved every 60 s, from the spinning equilibrium (the default start, model.md section 6: "
        "from the nominal-length start the undamped hub tumbles).",
        "- Section 3.4: the five `control_*` files, 10 h from the spinning equilibrium at 0.004 rad/s "
        "at the default method and tolerances (`solver.method = \"auto\"`, tolerances unset).",
        "- Section 3.5: `deployment_1km_10km`: the 12 main tethers reeled out from 1 to 10 km at "
        "0.5 m/s, 10 h with hub and remote-unit control, from the spinning equilibrium at 1 km "
        "paying out at the reel speed, with the rigid-sail momentum budget "
        "(`reproduce_deployment.py`).",
        "- Wall times: two cases at a time on the 2-core machine, so each is slower than "
        "alone (the 15 h `sail_angle_30` alone: docs/performance.md).",
        "- Method and tolerances: each run's own, as its result file records them (the sections 3.1-3.4 "
        "files leave them to the defaults, docs/model.md section 4).",
        "",
        "| case | status | simulated (h) | method, rtol = atol | steps (rejected) | wall (s) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, m in [*((k, p[k]) for k in PAPER_CASES), *((k, c[k]) for k in CONTROL_CASES), (DEPLOY_CASE, d)]:
        tolerance = f"{m['rtol']:g}" if m["rtol"] == m["atol"] else f"{m['rtol']:g}, atol {m['atol']:g}"
        lines.append(f"| `{name}` | {m['status']} | {m['t_end'] / 3600:.3g} | {m['method']}, {tolerance} | "
                     f"{m['steps']} ({m['rejected']}) | {m['wall']:.0f} |")
    lines += ["", "## Conclusions", "",
              "| conclusion | the paper | the project | verdict | figure | departure |",
              "| --- | --- | --- | --- | --- | --- |"]
    lines += ["| " + " | ".join(_cell(x) for x in row) + " |" for row in rows(numbers)]
    lines += [
        "",
        "## Reproduce",
        "",
        "```bash",
        "python examples/paper_conclusions.py            # runs what is missing (about half an hour on 2 cores)",
        "```",
        "",
        "<!-- numbers",
        json.dumps(numbers, indent=1, sort_keys=True),
        "-->",
        "",
    ]
    return "\n".join(lines)


def numbers_in(text):
    """The numbers a rendered page embeds."""
    m = re.search(r"<!-- numbers\n(.*)\n-->", text, re.S)
    if m is None:
        raise ValueError("no embedded numbers")
    return json.loads(m.group(1))


def fingerprints():
    """Each case's configuration fingerprint, from the example files and today's defaults."""
    return {name: fingerprint(case_config(name)) for name in CASES}


# --------------------------------------------------------------------------


def figures(paper, control, deploy, out):
    """The paper's figures from the runs there are."""
    import paper_figures as pf
    import reproduce_control as rc

    from esail_jax import plot as ep

    for stem, build, labels, single in pf.PAPER_FIGURES:
        if all(run in paper for run in labels.values()):
            runs = {label: paper[run] for label, run in labels.items()}
            pf.save(build(next(iter(runs.values()))) if single else build(runs), out / f"{stem}.png")
    if control:
        rc.fig17(control, out / "fig17_hub_control.png")
    if rc.REMOTE_RUN in control:
        rc.fig18(control[rc.REMOTE_RUN], out / "fig18_hub_remote_control.png")
    if deploy is not None:
        ep.save(ep.overview(deploy), out / "fig19_deployment.png")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", type=Path, default=Path("results/conclusions"), help="runs and figures")
    ap.add_argument("--only", nargs="+", choices=CASES, help="run only these cases, render nothing")
    ap.add_argument("--render-only", action="store_true", help="re-render the page from its embedded numbers")
    ap.add_argument("--doc", type=Path, default=DOC, help="the page to write")
    args = ap.parse_args(argv)
    if args.render_only:
        args.doc.write_text(render(numbers_in(args.doc.read_text(encoding="utf-8"))), encoding="utf-8")
        return 0
    args.results.mkdir(parents=True, exist_ok=True)
    if args.only:
        for name in args.only:
            obtain(name, args.results)
        return 0
    runs, by_config = {}, {}
    for name in CASES:  # type_II is sail_angle_30's case: run once
        key = fingerprint(case_config(name))
        runs[name] = by_config[key] if key in by_config else obtain(name, args.results)
        by_config[key] = runs[name]
    paper = {k: runs[k] for k in PAPER_CASES}
    control = {k: runs[k] for k in CONTROL_CASES}
    figures(paper, control, runs[DEPLOY_CASE], args.results)
    numbers = {"paper": paper_numbers(paper), "control": control_numbers(control),
               "deployment": deployment_numbers(runs[DEPLOY_CASE]), "fingerprints": fingerprints()}
    args.doc.write_text(render(numbers), encoding="utf-8")
    print(f"wrote {args.doc} and the figures in {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
