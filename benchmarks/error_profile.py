"""Which state components limit the step: the error test of one step, by group.

Integrates a case in chunks (``--method``, Dopri8 by default, at ``--rtol`` = atol,
default the config's 1e-8) and, at each chunk end, tries single steps of sizes ``--dt-min`` .. ``--dt-max``
from that state. For each it splits the controller's squared RMS error
(``sum (err / (atol + rtol max(|y0|, |y1|)))^2 / size``) by component group:
hub coordinates and rates, main-tether nodes along and across the tether,
remote-unit nodes, aux nodes. Prints, per chunk end, the largest step whose
error passes (norm <= 1) and each group's share of the error at the first
step that fails; written to ``results/error_profile.txt`` (or ``--out``).

    python benchmarks/error_profile.py                         # paper case, alpha = 30 deg, nominal start
    python benchmarks/error_profile.py --start equilibrium --duration 600
    python benchmarks/error_profile.py --start equilibrium --method ros34pw2 --rtol 1e-6
    python benchmarks/error_profile.py --config examples/deployment_1km_10km.toml --rtol 1e-7 \
        --duration 8000 --chunk 500 --dt-max 2
"""

import argparse

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import esail_jax as es
from esail_jax._model.dynamics import project, vector_field
from esail_jax._solvers.integrate import SOLVERS
from esail_jax._model.model import model_from_config
from esail_jax._drivers.simulate import solve
from esail_jax._model.deployment import deployment_segments
from esail_jax._model.system import assemble

from _table import write_table


def groups(structure):
    """Column index arrays of Q by part: hub, main nodes (without the RU node), RU nodes, aux nodes."""
    ne, n = structure.main_elements, structure.count
    main = 4 + np.arange(n * ne).reshape(n, ne)
    return {"hub": np.arange(4), "main": main[:, :-1].ravel(), "ru": main[:, -1], "aux": np.arange(4 + n * ne, structure.n_points)}


def tangents(q, structure):
    """Unit vector along each main-tether node's element towards the hub (3, n*ne), from positions (3, n)."""
    ne, n = structure.main_elements, structure.count
    nodes = q[:, 4:4 + n * ne].reshape(3, n, ne)
    prev = jnp.concatenate([jnp.broadcast_to(q[:, :1, None], (3, n, 1)), nodes[:, :, :-1]], axis=2)
    d = nodes - prev
    return (d / jnp.linalg.norm(d, axis=0, keepdims=True)).reshape(3, n * ne)


def shares(y0, y1, err, rtol, atol, structure):
    """(norm, {group: share of the squared RMS error}) of one step."""
    out = {}
    size = y0.q.size + y0.qd.size
    tan = tangents(y0.q, structure)
    for part, name in ((lambda s: s.q, "q"), (lambda s: s.qd, "qd")):
        a, b, e = part(y0), part(y1), part(err)
        scaled = e / (atol + rtol * jnp.maximum(jnp.abs(a), jnp.abs(b)))
        for g, cols in groups(structure).items():
            s = scaled[:, cols]
            if g in ("main", "ru"):
                t = tan[:, cols - 4]
                along = jnp.sum(s * t, axis=0)
                out[f"{g}_{name}_axial"] = float(jnp.sum(along ** 2))
                out[f"{g}_{name}_transverse"] = float(jnp.sum(s ** 2) - jnp.sum(along ** 2))
            else:
                out[f"{g}_{name}"] = float(jnp.sum(s ** 2))
    total = sum(out.values())
    return float(np.sqrt(total / size)), {k: v / total for k, v in out.items()}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=900.0)
    p.add_argument("--chunk", type=float, default=60.0)
    p.add_argument("--alpha", type=float, default=30.0)
    p.add_argument("--start", default="unstretched", choices=("unstretched", "equilibrium"))
    p.add_argument("--method", default="dopri8", choices=sorted(SOLVERS))
    p.add_argument("--rtol", type=float, default=1e-8, help="rtol = atol")
    p.add_argument("--dt-min", type=float, default=0.005)
    p.add_argument("--dt-max", type=float, default=5.0)
    p.add_argument("--config", default=None,
                   help="a TOML case instead of the paper's (--alpha and --start then unused); a deploying "
                        "one tries its steps on the system of the deployment segment reached")
    p.add_argument("--out", default="results/error_profile.txt")
    args = p.parse_args()

    chosen = {"output.duration": args.chunk, "output.save_interval": args.chunk, "output.progress": False,
              "solver.method": args.method, "solver.rtol": args.rtol, "solver.atol": args.rtol}
    if args.config is None:
        cfg = es.default_config().replace(**{"attitude.sail_angle_deg": args.alpha, "initial.state": args.start,
                                             **chosen})
        case = f"paper case, alpha = {args.alpha:g} deg, {args.start} start"
    else:
        cfg = es.load_config(args.config).replace(**chosen)
        case = args.config
    model = model_from_config(cfg)
    rtol, atol = float(model.controls.rtol), float(model.controls.atol)
    term, solver = diffrax.ODETerm(vector_field), SOLVERS[args.method]()

    standing = None if model.structure.deployment else assemble(model.structure, model.params)
    if model.structure.deployment:
        bounds, segments = deployment_segments(model.structure, model.params, jnp.asarray(args.duration))

    def system_at(t):
        """The System integrated at ``t`` (s): a deploying sail's changes at every node release."""
        if standing is not None:
            return standing
        k = min(int(np.searchsorted(np.asarray(bounds), t, side="right")) - 1, len(bounds) - 2)
        return assemble(model.structure, model.params, jax.tree.map(lambda x: x[k], segments))

    @jax.jit
    def trial(t, y, dt, system):
        state = solver.init(term, t, t + dt, y, system)
        y1, err, _, _, _ = solver.step(term, t, t + dt, y, system, state, False)
        return project(y1, system, t + dt), err

    dts = np.geomspace(args.dt_min, args.dt_max, 25)
    lines = [f"error profile: {args.method}, {case}, rtol {rtol:g}, atol {atol:g}",
             "t (s) | largest passing dt (s) | steps taken in the chunk | error shares at the first failing dt (> 5 %)"]
    y, t = None, 0.0
    while t < args.duration - 1e-9:
        chunk = eqx.tree_at(lambda m: (m.controls.start, m.controls.duration), model,
                            (jnp.asarray(t, jnp.float64), jnp.asarray(t + args.chunk, jnp.float64)))
        sol = solve(chunk, y)
        y, t = sol.final, float(sol.t_end)
        passing, fail = 0.0, None
        system = system_at(t)
        for dt in dts:
            y1, err = trial(t, y, dt, system)
            norm, sh = shares(y, y1, err, rtol, atol, model.structure)
            if norm <= 1.0:
                passing = dt
            elif fail is None:
                fail = (dt, sh)
        detail = ", ".join(f"{k} {v:.0%}" for k, v in sorted(fail[1].items(), key=lambda kv: -kv[1]) if v > 0.05) if fail else "-"
        lines.append(f"{t:7.0f} | {passing:8.3g} | {int(sol.stats['num_steps']):7d} | {detail}")
        print(lines[-1], flush=True)
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
