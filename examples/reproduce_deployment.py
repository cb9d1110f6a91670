"""Reproduce the deployment study of Du, Zhu & Li (2021), section 3.5 (Fig 19).

Runs ``deployment_1km_10km.toml`` (or a reduced variant: ``--count``,
``--elements``, ``--duration``), writes ``deployment.nc`` and
``fig19_deployment.png`` (tether length, hub and sail spin rates, control
effort, tensions), and prints the numbers behind the paper's conclusions:
the spin rates of hub and sail during deployment and how close they stay,
the spin rate angular momentum conservation alone would give at the end of
the reel-out, and the time to reach 0.0045 rad/s after deployment stops.

Beside the simulated values it prints the rigid-sail budget: the sail's
spin inertia ``J(L)`` as the tethers pay out (hub, reels, deployed main
tethers, remote units with their stowed auxiliary tether, deployed
auxiliary chords), and ``dH/dt = sat(k_c (w_des - w)) + m R sat(k_t (w_des
- w))`` integrated with ``w = H / J(L)``: the spin at the end of the
reel-out, its minimum, and when it is back within 1 % of ``w_des``. Then
the same budget with the inertia of the model's own spinning sail at the
final length once the reel-out stops (its spinning equilibrium, where the
auxiliary chords bow outward), which is what the simulation follows.

    python examples/reproduce_deployment.py                          # the paper's sail (~5 min on 2 cores)
    python examples/reproduce_deployment.py --duration 3600          # the first hour
    python examples/reproduce_deployment.py --budget-only            # the rigid budget alone (seconds)
    python examples/reproduce_deployment.py --load deployment_results/deployment.nc   # measure a run again
"""

import argparse
from pathlib import Path

import numpy as np

import esail_jax as es
from esail_jax.config import load_config_text

HERE = Path(__file__).resolve().parent


def spin_inertia(cfg, length):
    """Spin inertia (kg m^2) of the rigid, flat sail with main tethers of ``length`` (m) deployed."""
    m, r = cfg.main_tether.count, cfg.hub.radius
    rho, rho_aux = cfg.main_tether.linear_density, cfg.aux_tether.linear_density
    final = cfg.deployment.final_length
    big_r = r + length
    j = 0.5 * cfg.hub.mass * r**2
    j += m * rho * (final - length) * r**2  # undeployed main tether on the reels at the anchors
    j += m * rho * (big_r**3 - r**3) / 3.0  # deployed main tether, uniform from r to R
    ru = cfg.remote_unit.mass
    if cfg.aux_tether.enabled:
        sin, cos = np.sin(np.pi / m), np.cos(np.pi / m)
        chord, chord_final = 2.0 * big_r * sin, 2.0 * (r + final) * sin
        ru = ru + rho_aux * (chord_final - chord)  # the aux tether still stowed in each remote unit
        j += m * rho_aux * chord * ((big_r * cos) ** 2 + chord**2 / 12.0)
    return j + m * ru * big_r**2


def spinning_inertia(cfg, spins):
    """Spin inertia (kg m^2) of the sail at its final length in its spinning equilibrium at each of ``spins`` (rad/s).

    The model's own sail (``esail_jax._model.initial``'s equilibrium, the tethers
    stretched and the auxiliary chords bowed out by their centrifugal load),
    where :func:`spin_inertia` is a flat sail of straight chords.
    """
    from esail_jax._model import initial, observables
    from esail_jax._model.model import model_from_config
    from esail_jax._model.system import assemble

    out = []
    for spin in spins:  # the spin is a traced parameter: one compile
        still = cfg.replace(**{"deployment.enabled": False, "main_tether.length": cfg.deployment.final_length,
                               "hub.spin_rate": float(spin), "environment.gravity": False})
        built = model_from_config(still)
        system = assemble(built.structure, built.params)
        h = observables.angular_momentum(initial.start(system, "equilibrium"), system)
        out.append(float(np.linalg.norm(h)) / float(spin))
    return np.asarray(out)


def rigid_budget(cfg, dt=1.0, final_inertia=None):
    """The rigid sail's spin under saturated control while the tethers pay out: a dict of arrays and numbers.

    ``H' = sat(k_c (w_des - w), tau_max) + m R sat(k_t (w_des - w), F_max)`` inside the
    control window, ``w = H / J(L(t))``, explicit steps of ``dt`` s. ``final_inertia``
    ``(spins, J)``, e.g. from :func:`spinning_inertia`, replaces ``J`` once the reel-out
    has stopped: ``w`` then solves ``w J(w) = H``.
    """
    dep, c = cfg.deployment, cfg.control
    stop = dep.start + (dep.final_length - dep.initial_length) / dep.speed
    t = np.arange(0.0, cfg.output.duration + dt, dt)
    length = np.clip(dep.initial_length + dep.speed * (t - dep.start), dep.initial_length, dep.final_length)
    inertia = spin_inertia(cfg, length)
    h = np.empty_like(t)
    h[0] = inertia[0] * cfg.hub.spin_rate
    hub = c.mode in ("hub", "hub+remote")
    remote = c.mode == "hub+remote"
    control_stop = np.inf if c.stop is None else c.stop

    def spin(k):
        w = h[k] / inertia[k]
        if final_inertia is not None and t[k] >= stop:
            for _ in range(6):  # J changes by a few % over the spins of interest: converges in a few
                w = h[k] / np.interp(w, *final_inertia)
        return w

    w = np.empty_like(t)
    for k in range(len(t) - 1):
        w[k] = spin(k)
        torque = 0.0
        if c.start <= t[k] < control_stop:
            if hub:
                torque += np.clip(c.gain_hub * (c.desired_spin_rate - w[k]), -c.max_torque, c.max_torque)
            if remote:
                arm = cfg.hub.radius + length[k]
                torque += cfg.main_tether.count * arm * np.clip(
                    c.gain_remote * (c.desired_spin_rate - w[k]), -c.max_force, c.max_force)
        h[k + 1] = h[k] + dt * torque
    w[-1] = spin(len(t) - 1)
    after = np.nonzero((t > stop) & (w >= 0.99 * c.desired_spin_rate))[0]
    return {
        "t": t, "length": length, "inertia": inertia, "momentum": h, "spin": w, "stop": stop,
        "spin_at_stop": float(np.interp(stop, t, w)), "spin_min": float(w.min()),
        "recovery_h": float((t[after[0]] - stop) / 3600.0) if after.size else None,
    }


SPINS = np.linspace(0.003, 0.005, 5)  # rad/s: the spins of the table of spinning_inertia


def budget_lines(cfg, budget, spinning=None):
    """The rigid budget as text; ``spinning`` ``(inertias, budget)``: the same with the spinning sail's inertia."""
    c = cfg.control
    need = float(budget["inertia"][-1] * c.desired_spin_rate)
    stop = budget["stop"]
    window = budget["t"] <= stop
    gained = float(budget["momentum"][window][-1] - budget["momentum"][0])
    rec = budget["recovery_h"]
    lines = [
        "rigid-sail budget:",
        f"  J(L): {budget['inertia'][0]:.4g} kg m^2 at {cfg.deployment.initial_length:g} m, "
        f"{budget['inertia'][-1]:.4g} at {cfg.deployment.final_length:g} m",
        f"  H: {budget['momentum'][0]:.4g} N m s at the start; {need:.4g} needed for {c.desired_spin_rate:g} rad/s "
        f"at the final length; the saturated controls add {gained:.4g} during the reel-out",
        (f"  spin at the end of the reel-out {budget['spin_at_stop']:.5f} rad/s" if stop <= budget["t"][-1]
         else "  the reel-out does not end within the run")
        + f" (minimum {budget['spin_min']:.5f}; conservation alone: "
        f"{budget['momentum'][0] / budget['inertia'][-1]:.5f} at the final length)",
        "  back within 1 % of w_des " + (f"{rec:.2f} h after the reel-out stops" if rec is not None
                                         else "not within the run"),
    ]
    if spinning is None:
        return lines
    inertias, eq = spinning
    rec = eq["recovery_h"]
    return lines + [
        f"with the spinning sail's inertia once the reel-out stops (its equilibrium at "
        f"{cfg.deployment.final_length:g} m: J = {inertias[0]:.4g} .. {inertias[-1]:.4g} kg m^2 at "
        f"{SPINS[0]:g} .. {SPINS[-1]:g} rad/s, {inertias[0] / budget['inertia'][-1]:.4f} .. "
        f"{inertias[-1] / budget['inertia'][-1]:.4f} of the flat sail's):",
        f"  spin at the end of the reel-out {eq['spin_at_stop']:.5f} rad/s; back within 1 % of w_des "
        + (f"{rec:.2f} h after the reel-out stops" if rec is not None else "not within the run"),
    ]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=None, help="main tethers (default: the file's 12)")
    ap.add_argument("--elements", type=int, default=None, help="element capacity per main tether")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default 10 h)")
    ap.add_argument("--out", default="deployment_results")
    ap.add_argument("--budget-only", action="store_true", help="print the rigid-sail budget and stop")
    ap.add_argument("--load", type=Path, default=None, help="measure this run's NetCDF file instead of running")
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
    if args.budget_only:
        print("\n".join(budget_lines(cfg, rigid_budget(cfg))))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.load:
        ds = es.plot.load_run(args.load)
        cfg = load_config_text(ds.attrs["config"])
    else:
        ds = es.simulate(cfg)
        es.write_dataset(ds, out / "deployment.nc")
    budget = rigid_budget(cfg)
    inertias = spinning_inertia(cfg, SPINS)
    spinning = (inertias, rigid_budget(cfg, final_inertia=(SPINS, inertias)))
    es.plot.save(es.plot.overview(ds), out / "fig19_deployment.png")
    dep = cfg.deployment
    stop = dep.start + (dep.final_length - dep.initial_length) / dep.speed
    t = ds.time.values
    w_t, w_c = ds.spin_rate.values, ds.hub_spin_rate.values
    during = (t >= dep.start) & (t <= stop)
    gap = (w_c - w_t)[during]
    lines = [
        f"status {ds.attrs['status']}: {ds.attrs['message']}; {ds.attrs['num_steps']} steps, "
        f"{ds.attrs['wall_time']:.0f} s wall",
        f"during deployment: sail spin {w_t[during].min():.5f}..{w_t[during].max():.5f} rad/s, "
        f"hub spin {w_c[during].min():.5f}..{w_c[during].max():.5f} rad/s; w_c - w_t: mean {gap.mean():.2e}, "
        f"rms {np.sqrt(np.mean(gap**2)):.2e}, max |.| {np.abs(gap).max():.2e} rad/s",
        f"minimum main tension during deployment "
        f"{float(ds.tension_main_max.values[during].min()):.3e} N (largest along each tether), root "
        f"{float(ds.tension_main.values[during].min()):.3e} N; saves with a slack element: "
        f"{int(np.sum(ds.slack_elements.values[during] > 0))} of {int(during.sum())}",
        f"sail spin at the end of the reel-out {float(np.interp(stop, t, w_t)):.5f} rad/s, minimum {w_t.min():.5f}",
        f"angular momentum at the end of the reel-out "
        f"{float(np.interp(stop, t, np.linalg.norm(ds.angular_momentum.values, axis=1))):.4g} N m s "
        f"(rigid budget {float(np.interp(stop, budget['t'], budget['momentum'])):.4g})",
    ]
    reached = np.nonzero((t > stop) & (w_t >= 0.99 * cfg.control.desired_spin_rate))[0]
    lines.append("back within 1 % of w_des after the reel-out stops: "
                 + (f"{(t[reached[0]] - stop) / 3600:.2f} h" if reached.size else "not within the run"))
    lines += budget_lines(cfg, budget, spinning)
    text = "\n".join(lines)
    print(text)
    (out / "findings.txt").write_text(text + "\n")


if __name__ == "__main__":
    main()
