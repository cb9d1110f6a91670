"""esail_jax beside Exudyn: the same free-spinning sail in both codes, each at its fastest setting that meets the contract.

The case (:func:`case_config`): ``--tethers`` main tethers (default 4) of ``--length`` m (1 km),
``--elements`` elements each (8) with the lumped mass matrix, no auxiliary ring, no thrust, no
solar gravity, no control, from the unstretched start (``initial.state = "unstretched"``: straight
radial tethers at zero tension in rigid spin), ``--duration`` s (2000) saved every
``--save-interval`` s (1); the hub, remote units, tether density, EA, damping (0) and spin rate
are the default config's (the paper's). Exudyn (the C++ multibody code; ``pip install -e
".[bench]"``) gets the same model from the same config (:func:`build_exudyn`): the hub an
``ObjectRigidBody`` with the cylinder's mass and inertia plus the main tethers' anchor nodes'
lumped mass at the anchors (esail_jax eliminates the anchor nodes into the hub), every other node
a ``MassPoint`` with esail_jax's lumped mass (the remote unit's added at the tip), every element an
``ObjectConnectorSpringDamper`` whose force is esail_jax's element force (Green-Lagrange strain,
tension only, Kelvin-Voigt damping while taut) as an Exudyn symbolic user function, evaluated in
C++. Exudyn starts from esail_jax's own initial State (``es.start(model)``), handed over in a
file (:func:`export_start`), so both start from the same positions and velocities.

The saved series both codes report identically (:data:`SERIES`): the hub spin rate, the sail
spin rate of the remote units, each main tether's root tension and its largest element tension
(the remote units' radial distance is not among esail_jax's saved results).

What it measures:

1. **Accuracy.** Each code against a tight reference of its own model: esail_jax Dopri8 at
   rtol = atol = ``--reference-rtol`` (1e-12), Exudyn fixed-step RK44 at ``--exudyn-reference``
   steps per second (default 8x the finest candidate: 1024). The worst difference of each series
   over the first :data:`WINDOW` s (600, or ``--window``; the contract: :data:`CONTRACT` = 1e-3 of the series'
   swing in the reference there, as ``bench_core.py``) and over the whole run, and the last save
   before it exceeds 1e-3 of the swing over the run. And the two references against each other.
   The four tethers start identical, but the symmetric spin is unstable: their spread grows from
   round-off (the table prints it), and where it has grown every run, reference or not, parts from
   every other. Before that the two references agree to round-off: here within 6e-10 of each
   swing over the first 100 s, 1e-8 over 200 s.
2. **Exudyn's setting.** RK44 (explicit) at the largest step among 1/8, 1/16, ... s
   (``--exudyn-steps``) that is stable and meets the contract, the hub on Tait-Bryan angles
   (``--exudyn-rotation rxyz``: the free spin never tilts it near their 90 deg singularity). The
   explicit solvers' general hub, the rotation vector with Lie group integration (``rotvec``),
   loses the hub's spin rate by a biased drift per step (about 3e-17 rad/s per step here, so the
   more steps the worse: 2e-6 of the swing in 200 s at 1/1024 s) that the instability then
   amplifies, so it is run only for the record (``--rotvec-steps``), as is generalized-alpha
   (implicit, Euler parameters, spectral radius ``--galpha-rho``) at ``--galpha-steps``.
3. **esail_jax's setting.** ``esail run`` at its defaults (``solver.method = "auto"``), and at the
   loosest rtol = atol of ``--rtols`` that meets the contract (1e-5, 1e-6, 1e-7 and, since none of
   those does here, on to 1e-10).
4. **Timing.** Each as a whole process: ``esail run CONFIG.toml -o OUT.nc`` with the compilation
   cache filled by a warm-up run first (and the compile or cache load and run time its result file
   records), and a Python process (this script's ``--worker``) that imports Exudyn, builds the
   model from the start file, integrates and writes its series; plus esail_jax's in-process
   second run (``es.simulate`` of a config this process has compiled) and the worker's own build +
   solve. The repeats are interleaved (esail_jax, Exudyn, esail_jax, ...); medians of
   ``--repeats`` (5) with min-max, and step counts.

Exudyn runs at its fastest settings found here: one thread, its no-range-check module
(``sys.exudynFast``), its sparse linear solver (``EigenSparse``: 1.8x faster than the default
dense one on the 4 x 8 sail, 8x on 12 x 20), the mass matrix inverted body by body (2.5x), no
end-of-step accelerations (a fifth evaluation per step); esail_jax on one XLA thread
(``NPROC=1``, as ``esail run``). The runs and references are kept in ``benchmarks/results/exudyn/`` and reused while their case and
setting are unchanged (``--fresh``: recompute); the table is written to
``benchmarks/results/exudyn.md`` (or ``--out``). The default case takes about 6 minutes on 2 cores
at ``--repeats 1`` (the Exudyn reference alone 2), plus about 1 minute per further repeat; the
larger case's Exudyn reference alone about 6 minutes (0.34 ms per RK44 step).

    pip install -e ".[bench]"
    python benchmarks/bench_exudyn.py                        # 4 x 8 elements, 2000 s, 5 repeats
    python benchmarks/bench_exudyn.py --repeats 1
    python benchmarks/bench_exudyn.py --tethers 12 --elements 20 --duration 1000 --window 250 --esail-steps 64,128  # 12 x 20
"""

import argparse
import hashlib
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from datetime import date
from importlib.metadata import version
from pathlib import Path

import numpy as np

from _table import write_table

# esail_jax is imported inside the functions that use it: the Exudyn worker process (--worker)
# then loads numpy and Exudyn only, so its timing holds nothing of esail_jax.

os.environ.setdefault("NPROC", "1")
"""XLA:CPU on one thread in this process and its children, as ``esail run`` sets it
(``esail_jax._runtime.threads``): esail_jax's in-process runs at their best single-run setting,
beside Exudyn's one thread."""

HERE = Path(__file__).resolve().parent

SERIES = ("hub_spin_rate", "spin_rate", "tension_main", "tension_main_max")
"""Saved series compared: hub spin rate (rad/s), sail spin rate (rad/s), root tension per tether (N),
largest element tension per tether (N)."""

CONTRACT = 1e-3
"""The accuracy contract: each saved series within this fraction of its swing in the reference."""

WINDOW = 600.0
"""s: the contract's window, from the start (``--window``: shorter where the references part sooner,
as on 12 x 20 elements, whose symmetric spin parts them after ~280 s)."""

ROTATIONS = ("rxyz", "rotvec", "ep")
"""The Exudyn hub node's rotation parameters: Tait-Bryan angles (``NodeRigidBodyRxyz``; singular only
at a 90 deg tilt, which the free spin never nears), the rotation vector with Lie group integration
(``NodeRigidBodyRotVecLG``, the explicit solvers' general choice) and Euler parameters
(``NodeRigidBodyEP``, with their constraint: implicit solvers only)."""


def rk44(per_s, rotation="rxyz"):
    """An Exudyn setting: fixed-step explicit RK44 at ``1 / per_s`` s, the hub node's rotation in :data:`ROTATIONS`."""
    return {"solver": "rk44", "per_s": int(per_s), "rotation": rotation}


def galpha(per_s, rho):
    """An Exudyn setting: fixed-step generalized-alpha at ``1 / per_s`` s, spectral radius ``rho``, Euler parameters."""
    return {"solver": "galpha", "per_s": int(per_s), "rotation": "ep", "rho": float(rho)}


def describe(setting):
    """A table label of an Exudyn setting."""
    if setting["solver"] == "rk44":
        return f"RK44, h = 1/{setting['per_s']} s, hub {setting['rotation']}"
    return f"generalized-alpha rho {setting['rho']:g}, h = 1/{setting['per_s']} s"


# --------------------------------------------------------------------------
# The case, and the start handed to Exudyn


def case_config(tethers, elements, length, duration, save_interval):
    """The free-spin case as an :class:`esail_jax.Config` (solver at its defaults)."""
    import esail_jax as es

    return es.default_config().replace(**{
        "main_tether.count": tethers, "main_tether.elements": elements, "main_tether.length": length,
        "main_tether.mass_matrix": "lumped", "aux_tether.enabled": False,
        "environment.gravity": False, "environment.thrust": False, "control.mode": "none",
        "initial.state": "unstretched",
        "output.duration": duration, "output.save_interval": save_interval, "output.progress": False,
    })


def with_tolerance(cfg, rtol, method=None):
    """``cfg`` at rtol = atol (and ``method``, else the default ``auto``)."""
    return cfg.replace(**{"solver.method": method or "auto", "solver.rtol": rtol, "solver.atol": rtol})


def with_fixed_step(cfg, per_s):
    """``cfg`` with fixed RK4 steps of 1 / ``per_s`` s (Exudyn's RK44 setting, in esail_jax)."""
    return cfg.replace(**{"solver.method": "rk4", "solver.adaptive": False, "solver.dt0": 1.0 / per_s,
                          "solver.max_steps": int(cfg.output.duration * per_s) + 10})


def esail_setting(ds):
    """The method and its tolerance or fixed step of the run ``ds``, as the tables print it."""
    from esail_jax.config import load_config_text

    cfg = load_config_text(ds.attrs["config"])
    if not cfg.solver.adaptive:
        return f"{ds.attrs['method']}, fixed h = 1/{round(1.0 / cfg.solver.dt0):d} s"
    return f"{ds.attrs['method']}, rtol {ds.attrs['rtol']:g}"


def export_start(cfg, path):
    """Write what Exudyn needs to ``path`` (.npz): esail_jax's initial State and the model's numbers.

    Arrays (SI): ``q``, ``qd`` (3, n) the start's coordinates and rates (hub points ``p_i, p_j, u,
    v``, then each main tether's free nodes, tether-major); ``anchors`` (m, 3) anchor body
    coordinates relative to the hub centre ``p_i`` (m); ``l0`` (m, Ne) element rest lengths (m);
    ``ru_mass`` (m,) kg; scalars ``d`` (m), ``hub_mass`` (kg), ``hub_radius``, ``hub_height`` (m),
    ``ea`` (N), ``damping`` (s), ``rho`` (kg/m), ``duration``, ``save_interval`` (s).
    """
    import esail_jax as es

    model = es.model_from_config(cfg)
    s = model.structure
    if not s.main_lumped or s.aux or s.deployment or s.smooth_tension or s.control_mode != "none":
        raise SystemExit("the Exudyn model is point masses and tension-only springs: lumped main tethers only, "
                         "no aux ring, deployment, smooth tension or control")
    y0 = es.start(model)
    system = es.assemble(s, model.params)
    p, c = model.params, np.asarray(system.anchor_coeffs)
    d = float(system.d)
    np.savez(path, q=np.asarray(y0.q), qd=np.asarray(y0.qd), anchors=np.stack([c[1] * d, c[2], c[3]], axis=1),
             l0=np.asarray(system.l0_main), ru_mass=np.asarray(system.ru_mass), d=d,
             hub_mass=float(p.hub_mass), hub_radius=float(p.hub_radius), hub_height=float(p.hub_height),
             ea=float(system.ea_main), damping=float(p.main_damping), rho=float(p.main_linear_density),
             duration=float(cfg.output.duration), save_interval=float(cfg.output.save_interval))


# --------------------------------------------------------------------------
# The Exudyn model (the worker process)


def hub_inertia(start):
    """(mass kg, inertia (3, 3) kg m^2 about the hub centre in body axes, centre of mass (3,) m) of the hub
    with the main tethers' anchor nodes: the cylinder plus each root element's lumped half at its anchor."""
    m, r, hgt = float(start["hub_mass"]), float(start["hub_radius"]), float(start["hub_height"])
    jt = m * (3.0 * r**2 + hgt**2) / 12.0
    inertia = np.diag([m * r**2 / 2.0, jt, jt])
    anchors = start["anchors"]
    lumps = 0.5 * float(start["rho"]) * start["l0"][:, 0]
    for mass, a in zip(lumps, anchors, strict=True):
        inertia = inertia + mass * ((a @ a) * np.eye(3) - np.outer(a, a))
    total = m + lumps.sum()
    return total, inertia, (lumps[:, None] * anchors).sum(axis=0) / total


def node_masses(start):
    """Lumped masses (m, Ne) kg of each main tether's free nodes, the remote unit on the last (esail's lumped matrix)."""
    half = 0.5 * float(start["rho"]) * start["l0"]
    out = half.copy()
    out[:, :-1] += half[:, 1:]
    out[:, -1] += start["ru_mass"]
    return out


def element_force(l0, ea, damping):
    """Exudyn ``springForceUserFunction`` of one element: esail_jax's tension (N) from the length change.

    ``deltaL`` = current length - ``l0`` (m), ``deltaL_t`` its rate (m/s). The tension
    ``N L / l0`` with ``N = EA (max(eps, 0) + damping deps/dt [eps > 0])``, ``eps = (L^2 - l0^2) / (2 l0^2)``
    (docs/model.md section 3); written with Exudyn's symbolic ``max`` and ``IfThenElse`` so that it
    is recorded as a symbolic (C++) function.
    """
    import exudyn

    esym = exudyn.symbolic

    def springForceUserFunction(mbs, t, itemNumber, deltaL, deltaL_t, stiffness, damping_, force):
        length = l0 + deltaL
        eps = (length * length - l0 * l0) / (2.0 * l0 * l0)
        taut = esym.IfThenElse(eps > 0.0, esym.Real(1.0), esym.Real(0.0))
        n = ea * (esym.max(eps, esym.Real(0.0)) + damping * taut * length * deltaL_t / (l0 * l0))
        return n * length / l0

    return springForceUserFunction


def hub_frame(q, qd, d):
    """(rotation body -> inertial (3, 3), inertial angular velocity (3,) rad/s) from esail's hub columns (3, 4)."""
    a = np.stack([(q[:, 1] - q[:, 0]) / d, q[:, 2], q[:, 3]], axis=1)
    ad = np.stack([(qd[:, 1] - qd[:, 0]) / d, qd[:, 2], qd[:, 3]], axis=1)
    return a, 0.5 * np.cross(a.T, ad.T).sum(axis=0)


def build_exudyn(start, rotation):
    """Build the Exudyn model of ``start`` (the :func:`export_start` arrays); returns ``(mbs, sensors, keep)``.

    ``rotation`` is the hub node's rotation parameters (:data:`ROTATIONS`). ``sensors``: name ->
    sensor index (or a list of them); ``keep`` holds the symbolic user functions, which must
    outlive the run.
    """
    import exudyn as exu
    from exudyn import itemInterface as ii
    from exudyn import rigidBodyUtilities as rbu
    from exudyn.advancedUtilities import CreateSymbolicUserFunction

    out = exu.OutputVariableType
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    q, qd, l0 = start["q"], start["qd"], start["l0"]
    count, elements = l0.shape
    rot, omega = hub_frame(q[:, :4], qd[:, :4], float(start["d"]))
    if rotation == "rotvec":
        node = mbs.AddNode(ii.NodeRigidBodyRotVecLG(
            referenceCoordinates=[*q[:, 0], *rbu.RotationMatrix2RotationVector(rot)],
            initialVelocities=[*qd[:, 0], *(rot.T @ omega)]))  # body-frame angular velocity
    elif rotation == "rxyz":
        angles = rbu.RotationMatrix2RotXYZ(rot)
        node = mbs.AddNode(ii.NodeRigidBodyRxyz(referenceCoordinates=[*q[:, 0], *angles],
                                                initialVelocities=[*qd[:, 0], *rbu.AngularVelocity2RotXYZ_t(omega, angles)]))
    else:
        ep = rbu.RotationMatrix2EulerParameters(rot)
        node = mbs.AddNode(ii.NodeRigidBodyEP(referenceCoordinates=[*q[:, 0], *ep],
                                              initialVelocities=[*qd[:, 0], *rbu.AngularVelocity2EulerParameters_t(omega, ep)]))
    mass, inertia, com = hub_inertia(start)
    j = inertia
    body = mbs.AddObject(ii.ObjectRigidBody(nodeNumber=node, mass=mass, centerOfMass=list(com),
                                            inertia=[j[0, 0], j[1, 1], j[2, 2], j[1, 2], j[0, 2], j[0, 1]]))
    masses = node_masses(start)
    keep, tension, ru_pos, ru_vel = {}, [], [], []
    column = 4
    for i in range(count):
        prev = mbs.AddMarker(ii.MarkerBodyPosition(bodyNumber=body, localPosition=list(start["anchors"][i])))
        for k in range(elements):
            point = mbs.AddNode(ii.NodePoint(referenceCoordinates=list(q[:, column]),
                                             initialVelocities=list(qd[:, column])))
            mbs.AddObject(ii.MassPoint(nodeNumber=point, mass=float(masses[i, k])))
            marker = mbs.AddMarker(ii.MarkerNodePosition(nodeNumber=point))
            rest = float(l0[i, k])
            if rest not in keep:
                keep[rest] = CreateSymbolicUserFunction(
                    mbs, element_force(rest, float(start["ea"]), float(start["damping"])),
                    "springForceUserFunction", itemTypeName="ObjectConnectorSpringDamper")
            spring = mbs.AddObject(ii.ObjectConnectorSpringDamper(
                markerNumbers=[prev, marker], referenceLength=rest, stiffness=float(start["ea"]) / rest,
                springForceUserFunction=keep[rest]))
            tension.append(mbs.AddSensor(ii.SensorObject(objectNumber=spring, storeInternal=True,
                                                         outputVariableType=out.Force)))
            prev, column = marker, column + 1
        ru_pos.append(mbs.AddSensor(ii.SensorNode(nodeNumber=point, storeInternal=True, outputVariableType=out.Position)))
        ru_vel.append(mbs.AddSensor(ii.SensorNode(nodeNumber=point, storeInternal=True, outputVariableType=out.Velocity)))
    hub = {name: mbs.AddSensor(ii.SensorNode(nodeNumber=node, storeInternal=True, outputVariableType=kind))
           for name, kind in [("hub_pos", out.Position), ("hub_vel", out.Velocity),
                              ("hub_omega_b", out.AngularVelocityLocal), ("hub_rot", out.RotationMatrix)]}
    mbs.Assemble()
    return mbs, {"tension": tension, "ru_pos": ru_pos, "ru_vel": ru_vel, **hub}, keep


def settings(start, setting):
    """Exudyn SimulationSettings of ``setting`` (:func:`rk44`, :func:`galpha`): fixed steps over the run,
    sensors every save interval, one thread."""
    import exudyn as exu

    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.endTime = float(start["duration"])
    ti.numberOfSteps = int(round(ti.endTime * setting["per_s"]))
    ti.verboseMode = 0
    ss.solution.file.write = False
    ss.solution.sensors.writePeriod = float(start["save_interval"])
    ss.show.computationTime = False
    ss.parallel.numberOfThreads = 1
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse  # 1.8x the default dense one here, 8x on 12 x 20
    if setting["solver"] == "rk44":
        ti.explicit.useLieGroupIntegration = setting["rotation"] == "rotvec"
        ti.explicit.computeMassMatrixInversePerBody = True  # 2.5x faster than one system inverse here
        ti.explicit.computeEndOfStepAccelerations = False  # no fifth evaluation per step
        ti.explicit.eliminateConstraints = False  # there are none
    else:
        ti.generalizedAlpha.spectralRadius = setting["rho"]
    return ss


def run_worker(start_path, setting, out_path):
    """The worker process: build the Exudyn model, integrate at ``setting``, write the sensors' series to ``out_path`` (.npz).

    Written arrays: ``t`` (k,) s; ``hub_pos``, ``hub_vel`` (k, 3) m, m/s; ``hub_omega_b`` (k, 3)
    body-frame angular velocity, rad/s; ``hub_rot`` (k, 9); ``ru_pos``, ``ru_vel`` (m, k, 3);
    ``tension`` (m, Ne, k) N; and ``info``, a JSON string: status, build and solve seconds, steps,
    Newton iterations and Jacobians, Exudyn's version.
    """
    t0 = time.perf_counter()
    sys.exudynFast = True  # Exudyn's module without range checks (its fastest)
    import exudyn as exu

    start = dict(np.load(start_path))
    mbs, sensors, _keep = build_exudyn(start, setting["rotation"])
    ss = settings(start, setting)
    kind = exu.DynamicSolverType.RK44 if setting["solver"] == "rk44" else exu.DynamicSolverType.GeneralizedAlpha
    t1 = time.perf_counter()
    status = "ok"
    try:
        mbs.SolveDynamic(ss, solverType=kind)
    except Exception as exc:  # an unstable implicit step ends in a solver error (an explicit one in NaN)
        status = f"failed: {type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"
    t2 = time.perf_counter()
    it = mbs.sys["dynamicSolver"].it
    data = {name: mbs.GetSensorStoredData(idx) for name, idx in sensors.items() if not isinstance(idx, list)}
    arrays = {"t": data["hub_pos"][:, 0], **{k: v[:, 1:] for k, v in data.items()}}
    for name in ("ru_pos", "ru_vel"):
        arrays[name] = np.stack([mbs.GetSensorStoredData(i)[:, 1:] for i in sensors[name]])
    forces = np.stack([mbs.GetSensorStoredData(i)[:, 1:] for i in sensors["tension"]])
    arrays["tension"] = np.linalg.norm(forces, axis=2).reshape(*start["l0"].shape, -1)
    info = {"status": status, "build_s": t1 - t0, "solve_s": t2 - t1,
            "steps": int(it.currentStepIndex) - 1,  # Exudyn counts from 1
            "newton": int(it.newtonStepsCount), "jacobians": int(it.newtonJacobiCount), "exudyn": exu.__version__}
    np.savez(out_path, info=json.dumps(info), **arrays)


# --------------------------------------------------------------------------
# Series, differences


def exudyn_series(path, ru_mass, times):
    """({series: array}, info dict) of an Exudyn run file at the saved ``times`` (k,) s, in esail_jax's definitions.

    ``hub_spin_rate`` (k,) the body-frame x angular velocity (= w . Xb), rad/s; ``spin_rate`` (k,)
    the remote units' spin about the spin normal ``n`` (docs/model.md section 9; relative to the
    hub centre, weighted by ``ru_mass`` (m,) kg), rad/s; ``tension_main`` (k, m) root element
    tensions and ``tension_main_max`` (k, m) the largest, N. Saves a run did not reach are NaN.
    """
    f = dict(np.load(path))
    info = json.loads(str(f.pop("info")))
    if np.abs(f["t"] - times[: f["t"].size]).max(initial=0.0) > 1e-9 or f["t"].size > times.size:
        raise SystemExit(f"{path}: the Exudyn sensors' times are not esail_jax's saved times")
    b = f["ru_pos"] - f["hub_pos"][None]  # (m, k, 3)
    bd = f["ru_vel"] - f["hub_vel"][None]
    if b.shape[0] >= 3:
        n = np.cross(b, np.roll(b, -1, axis=0)).sum(axis=0)
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
    else:
        n = f["hub_rot"].reshape(-1, 3, 3)[:, :, 0]
    w = ru_mass[:, None]
    h = np.sum(w * np.einsum("mkx,kx->mk", np.cross(b, bd), n), axis=0)
    bn = np.cross(b, n[None])
    series = {
        "hub_spin_rate": f["hub_omega_b"][:, 0],
        "spin_rate": h / np.sum(w * np.sum(bn * bn, axis=2), axis=0),
        "tension_main": f["tension"][:, 0, :].T,
        "tension_main_max": f["tension"].max(axis=1).T,
    }
    missing = times.size - f["t"].size
    return {k: np.concatenate([v, np.full((missing,) + v.shape[1:], np.nan)]) for k, v in series.items()}, info


def esail_series(ds):
    """(times (k,) s, {series: array}) of an esail_jax Dataset."""
    return ds.time.values, {name: ds[name].values for name in SERIES}


def differences(run, ref, times, window=None):
    """{series: worst |run - ref| over ``t <= window`` s (all if None) / the reference's swing there}.

    The swing is the largest peak-to-peak over the series' columns; a non-finite run gives ``inf``.
    """
    keep = np.ones(times.shape, bool) if window is None else times <= window + 1e-9
    out = {}
    for name in SERIES:
        a, b = np.asarray(run[name])[keep], np.asarray(ref[name])[keep]
        gap = np.abs(a - b).max() if np.all(np.isfinite(a)) else np.inf
        out[name] = float(gap / max(np.ptp(b, axis=0).max(), 1e-300))
    return out


def held_until(run, ref, times, names=SERIES, level=CONTRACT):
    """The last saved time (s) before ``run`` parts from ``ref`` by more than ``level`` of a series' swing over the run."""
    gaps = []
    for name in names:
        a, b = np.asarray(run[name]), np.asarray(ref[name])
        scale = max(np.ptp(b, axis=0).max(), 1e-300)
        gaps.append(np.abs(a - b).reshape(len(times), -1).max(axis=1) / scale)
    over = np.flatnonzero(~(np.max(np.stack(gaps), axis=0) <= level))  # a NaN counts as parted
    return float(times[-1]) if over.size == 0 else float(times[max(over[0] - 1, 0)])


def spread_growth(ref, times, marks):
    """Largest spread (max - min, N) of the main tethers' root tensions in ``ref`` up to each time of ``marks`` (s).

    The tethers start identical; a spread that grows from round-off shows the symmetric spin is
    unstable, and where it has grown each code's (and each tolerance's) round-off has been amplified.
    """
    tension = np.asarray(ref["tension_main"])
    spread_ = tension.max(axis=1) - tension.min(axis=1)
    return {m: float(spread_[times <= m + 1e-9].max()) for m in marks if m <= times[-1] + 1e-9}


def worst(errs):
    """``"value (series)"`` of the largest of :func:`differences`."""
    name = max(errs, key=errs.get)
    return f"{errs[name]:.1e} ({name})"


# --------------------------------------------------------------------------
# Runs (kept in the store while their inputs are unchanged)


def _key(*parts):
    """A short digest of ``parts`` (their str), naming a kept run."""
    return hashlib.sha256("\n".join(map(str, parts)).encode()).hexdigest()[:12]


def esail_run(cfg, store, name, fresh, may_fail=False):
    """The esail_jax run of ``cfg``, in this process (``es.simulate``), kept as ``store/name-KEY.nc``
    (a run that did not complete: an exit, or its status where ``may_fail``)."""
    import esail_jax as es
    import xarray as xr

    path = store / f"{name}-{_key(cfg.to_toml())}.nc"
    if path.exists() and not fresh:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            return ds.load()
    ds = es.simulate(cfg)
    if ds.attrs["status"] != "ok" and may_fail:
        print(f"esail_jax {name}: {ds.attrs['status']}: {ds.attrs['message']}", flush=True)
        return ds.attrs["status"]
    if ds.attrs["status"] != "ok":
        raise SystemExit(f"esail_jax {name}: {ds.attrs['status']}: {ds.attrs['message']}")
    es.write_dataset(ds, path)
    return ds


def _contents(path):
    """A digest of the arrays of an .npz file (its bytes hold the time it was written)."""
    digest = hashlib.sha256()
    with np.load(path) as f:
        for name in sorted(f.files):
            digest.update(name.encode() + np.ascontiguousarray(f[name]).tobytes())
    return digest.hexdigest()


def worker_command(start, setting, out):
    """The command line of one Exudyn worker process (``setting`` a dict of :func:`rk44` or :func:`galpha`)."""
    return [sys.executable, str(Path(__file__).resolve()), "--worker", str(start),
            "--setting", json.dumps(setting, sort_keys=True), "--result", str(out)]


def exudyn_run(start, setting, store, fresh):
    """Path of the Exudyn run file of ``setting`` (``store/exudyn-...-KEY.npz``), run in a worker process if not kept."""
    tag = "-".join(str(setting[k]) for k in sorted(setting))
    path = store / f"exudyn-{tag}-{_key(_contents(start), json.dumps(setting, sort_keys=True))}.npz"
    if fresh or not path.exists():
        subprocess.run(worker_command(start, setting, path), check=True, stdout=subprocess.DEVNULL)
    return path


# --------------------------------------------------------------------------
# Timing


def esail_command(toml, out):
    """``esail run TOML -o OUT`` (the entry point beside this Python, else on PATH)."""
    exe = Path(sys.executable).with_name("esail")
    return [str(exe) if exe.exists() else (shutil.which("esail") or "esail"), "run", str(toml), "-o", str(out)]


def timed(command, env=None):
    """Wall time (s) of one process ``command`` (a list; ``env``: its environment, None: this one's); its
    output is kept back, a failure ends the benchmark."""
    t0 = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if done.returncode:
        raise SystemExit(f"{' '.join(command)} exited {done.returncode}: {done.stderr[-2000:]}")
    return wall


def spread(values):
    """``"median (min-max)"`` of seconds."""
    return f"{statistics.median(values):.2f} ({min(values):.2f}-{max(values):.2f})"


# --------------------------------------------------------------------------


def timing_runs(runs, start, chosen, store, repeats):
    """Wall times (s), interleaved ``repeats`` times: {name: [...]}.

    For each esail_jax setting of ``runs`` (label -> (Config, Dataset)): ``label``, a whole
    ``esail run`` process (and ``label + " compile"``, ``label + " run"``: the compile or cache
    load and the whole run as the process's result file records them), and ``label + " in
    process"``, a further ``es.simulate`` in this process.
    For Exudyn at the setting ``chosen`` (None: not timed): ``"exudyn"``, a whole worker
    process, and ``"exudyn in process"``, its build + solve. Before the repeats every setting runs
    once untimed: as a process (which fills the compilation cache) and in this process (which
    compiles it here); the Exudyn worker once too.
    """
    import esail_jax as es
    import xarray as xr

    tomls, nc, npz = {}, store / "timing.nc", store / "timing.npz"
    exudyn = worker_command(start, chosen, npz) if chosen else None
    for label, (cfg, _) in runs.items():
        tomls[label] = store / f"timing-{start.stem}-{label.replace(' ', '').replace('/', '_')}.toml"
        tomls[label].write_text(cfg.to_toml())
        timed(esail_command(tomls[label], nc))
        es.simulate(cfg)
    if exudyn:
        timed(exudyn)
    out = {name: [] for label in runs for name in (label, label + " in process")}
    out.update({"exudyn": [], "exudyn in process": []})
    for i in range(repeats):
        for label in runs:
            out[label].append(timed(esail_command(tomls[label], nc)))
            with xr.open_dataset(nc, engine="h5netcdf") as ds:  # what the process says it spent
                out.setdefault(label + " compile", []).append(float(ds.attrs["compile_time"]))
                out.setdefault(label + " run", []).append(float(ds.attrs["wall_time"]))
        if exudyn:
            out["exudyn"].append(timed(exudyn))
            info = json.loads(str(np.load(npz)["info"]))
            out["exudyn in process"].append(info["build_s"] + info["solve_s"])
        for label, (cfg, _) in runs.items():
            t0 = time.perf_counter()
            es.simulate(cfg)
            out[label + " in process"].append(time.perf_counter() - t0)
        print(f"timing {i + 1}/{repeats}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in out.items() if v), flush=True)
    return out


def parse_steps(text):
    """``"8,16,32"`` -> [8, 16, 32] (steps per second)."""
    return [int(x) for x in text.split(",") if x.strip()]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tethers", type=int, default=4)
    ap.add_argument("--elements", type=int, default=8, help="elements per main tether")
    ap.add_argument("--length", type=float, default=1000.0, help="main tether length, m")
    ap.add_argument("--duration", type=float, default=2000.0, help="simulated seconds")
    ap.add_argument("--save-interval", type=float, default=1.0, help="s between saved samples")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats of each setting")
    ap.add_argument("--window", type=float, default=WINDOW,
                    help="s from the start over which the contract is judged (before the references part)")
    ap.add_argument("--rtols", default="1e-5,1e-6,1e-7,1e-8,1e-9,1e-10",
                    help="esail_jax rtol = atol tried, loosest first, until one meets the contract")
    ap.add_argument("--esail-steps", default="8,16,32,64",
                    help="esail_jax fixed RK4 steps per second tried, fewest first, until one meets the contract")
    ap.add_argument("--reference-rtol", type=float, default=1e-12, help="esail_jax's Dopri8 reference")
    ap.add_argument("--exudyn-steps", default="8,16,32,64,128",
                    help="RK44 steps per second tried, largest step first, until one meets the contract")
    ap.add_argument("--exudyn-reference", type=int, default=None,
                    help="RK44 reference steps per second (default: 8x the most of --exudyn-steps)")
    ap.add_argument("--exudyn-rotation", default="rxyz", choices=ROTATIONS[:2], help="the hub node's rotation for RK44")
    ap.add_argument("--rotvec-steps", default="64",
                    help="RK44 steps per second also run with the rotation-vector Lie group hub, for the record")
    ap.add_argument("--galpha-steps", default="16,64", help="generalized-alpha steps per second, for the record")
    ap.add_argument("--galpha-rho", type=float, default=0.9, help="generalized-alpha spectral radius (Exudyn's default)")
    ap.add_argument("--store", default=str(HERE / "results" / "exudyn"))
    ap.add_argument("--fresh", action="store_true", help="recompute the kept runs")
    ap.add_argument("--out", default=str(HERE / "results" / "exudyn.md"))
    ap.add_argument("--worker", metavar="START.npz", help=argparse.SUPPRESS)
    ap.add_argument("--setting", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return run_worker(args.worker, json.loads(args.setting), args.result)
    try:
        import exudyn
    except ImportError:
        raise SystemExit('bench_exudyn.py needs Exudyn: pip install -e ".[bench]" (or pip install "exudyn>=1.13")') from None
    import jax

    store = Path(args.store)
    store.mkdir(parents=True, exist_ok=True)
    steps = sorted(parse_steps(args.exudyn_steps))
    ref_steps = args.exudyn_reference or 8 * steps[-1]
    if ref_steps < 8 * steps[-1]:
        raise SystemExit(f"--exudyn-reference {ref_steps} must be at least 8x the most of --exudyn-steps ({steps[-1]})")
    cfg = case_config(args.tethers, args.elements, args.length, args.duration, args.save_interval)
    tag = f"{args.tethers}x{args.elements}-{args.length:g}m-{args.duration:g}s"
    start = store / f"start-{tag}.npz"
    export_start(cfg, start)
    ru_mass = np.load(start)["ru_mass"]
    window = min(args.window, args.duration)
    lines = [
        f"# esail_jax beside Exudyn, {date.today().isoformat()}, {platform.machine()} {platform.processor() or ''}".rstrip()
        + f", {os.cpu_count()} cores",
        "",
        f"Free spin: {args.tethers} main tethers of {args.length:g} m, {args.elements} lumped elements each, no aux "
        f"ring, thrust, gravity or control, unstretched start, {args.duration:g} s saved every {args.save_interval:g} s; "
        f"esail_jax {version('esail_jax')} (JAX {jax.__version__}), Exudyn {exudyn.__version__} (one thread). "
        f"Differences: the worst over the first {window:g} s (the contract: {CONTRACT:g}) and over the run, as a "
        f"fraction of the series' swing in the reference there; 'within L until': the last save before a difference "
        f"exceeds L of the swing over the run; series {', '.join(SERIES)}.",
        "",
    ]

    # 1. references, and the two models against each other
    t0 = time.perf_counter()
    ref_es = esail_run(with_tolerance(cfg, args.reference_rtol, "dopri8"), store, f"esail-{tag}-reference", args.fresh)
    times, ref_e = esail_series(ref_es)
    print(f"esail_jax reference: {ref_es.attrs['num_steps']} steps [{time.perf_counter() - t0:.0f} s]", flush=True)
    t0 = time.perf_counter()
    reference = rk44(ref_steps, args.exudyn_rotation)
    ref_x, info_x = exudyn_series(exudyn_run(start, reference, store, args.fresh), ru_mass, times)
    print(f"Exudyn reference: {info_x['steps']} steps [{time.perf_counter() - t0:.0f} s]", flush=True)
    lines += [
        f"## The two models: Exudyn's reference ({describe(reference)}) against esail_jax's (dopri8, rtol "
        f"{args.reference_rtol:g})",
        "",
        f"| series | worst difference / swing, first {window:g} s | over the run | within 1e-6 until (s) "
        "| within 1e-3 until (s) |",
        "| --- | --- | --- | --- | --- |",
    ]
    first, whole = differences(ref_x, ref_e, times, window), differences(ref_x, ref_e, times)
    for name in SERIES:
        lines.append(f"| {name} | {first[name]:.1e} | {whole[name]:.1e} | {held_until(ref_x, ref_e, times, [name], 1e-6):g} "
                     f"| {held_until(ref_x, ref_e, times, [name]):g} |")
    growth = spread_growth(ref_e, times, sorted({100.0, 300.0, window, 1000.0, float(times[-1])}))
    lines += ["", "Spread (max - min) of the tethers' root tensions in esail_jax's reference, N, up to t = "
              + ", ".join(f"{t:g} s: {v:.1e}" for t, v in growth.items())
              + " (identical tethers at the start: where the spread has grown from round-off, each run's "
              "round-off is amplified and the runs part)."]
    print("\n".join(lines[-len(SERIES) - 2:]), flush=True)

    # 2-3. each code's runs against its own reference
    lines += [
        "",
        "## Accuracy against each code's own reference",
        "",
        f"| code | setting | steps (rejected) | worst / swing, first {window:g} s (series) | over the run | "
        "within 1e-3 until (s) | contract |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        f"| esail_jax | reference: dopri8, rtol {args.reference_rtol:g} | {ref_es.attrs['num_steps']} "
        f"({ref_es.attrs['num_rejected_steps']}) | - | - | - | - |",
        f"| Exudyn | reference: {describe(reference)} | {info_x['steps']} | - | - | - | - |",
    ]

    def row(code, label, count, run, ref):
        errs = differences(run, ref, times, window)
        ok = max(errs.values()) <= CONTRACT
        lines.append(f"| {code} | {label} | {count} | {worst(errs)} | {worst(differences(run, ref, times))} "
                     f"| {held_until(run, ref, times):g} | {'meets' if ok else 'fails'} |")
        print(lines[-1], flush=True)
        return ok

    def esail_row(label, c, name, may_fail=False):
        ds = esail_run(c, store, f"esail-{tag}-{name}", args.fresh, may_fail)
        if isinstance(ds, str):
            lines.append(f"| esail_jax | {label}{c.solver.method}, fixed h = 1/{round(1 / c.solver.dt0):d} s "
                         f"(unstable: the run ends with status {ds}) | - | inf | inf | 0 | fails |")
            return False, None
        ok = row("esail_jax", f"{label}{esail_setting(ds)}",
                 f"{ds.attrs['num_steps']} ({ds.attrs['num_rejected_steps']})", esail_series(ds)[1], ref_e)
        return ok, ds

    def exudyn_row(setting, label=""):
        run, info = exudyn_series(exudyn_run(start, setting, store, args.fresh), ru_mass, times)
        count = str(info["steps"])
        if setting["solver"] == "galpha":
            count += f", {info['newton']} Newton iterations, {info['jacobians']} Jacobians"
        status = "" if info["status"] == "ok" else f" ({info['status']})"
        if not status and not all(np.all(np.isfinite(v)) for v in run.values()):
            status = " (unstable: non-finite)"
        return row("Exudyn", f"{label}{describe(setting)}{status}", count, run, ref_x) and not status, info

    runs = {"default": (cfg, esail_row("default: ", cfg, "default")[1])}
    chosen_rtol = None
    for rtol in (float(x) for x in args.rtols.split(",")):
        ok, ds = esail_row("", with_tolerance(cfg, rtol), f"rtol{rtol:g}")
        if ok:
            chosen_rtol = rtol
            runs[f"rtol {rtol:g}"] = (with_tolerance(cfg, rtol), ds)
            break
    for per_s in sorted(parse_steps(args.esail_steps)):
        ok, ds = esail_row("", with_fixed_step(cfg, per_s), f"rk4-fixed{per_s}", may_fail=True)
        if ok:
            runs[f"fixed h = 1/{per_s} s"] = (with_fixed_step(cfg, per_s), ds)
            break
    chosen = None
    for per_s in steps:
        if exudyn_row(rk44(per_s, args.exudyn_rotation))[0]:
            chosen = rk44(per_s, args.exudyn_rotation)
            break
    for per_s in parse_steps(args.rotvec_steps) if args.exudyn_rotation != "rotvec" else []:
        exudyn_row(rk44(per_s, "rotvec"), "for the record: ")
    galphas = [(g, exudyn_row(g, "for the record: ")[1]) for g in (galpha(n, args.galpha_rho)
                                                                  for n in parse_steps(args.galpha_steps))]

    # 4. timing, interleaved
    timing = timing_runs(runs, start, chosen, store, args.repeats)
    lines += [
        "",
        f"## Wall time, s: median (min-max) of {args.repeats}, interleaved",
        "",
        "| code | setting | whole process | of which, as the run records it: compile (cache load), run | "
        "in process | steps (rejected) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for label, (_, ds) in runs.items():
        lines.append(f"| esail_jax | `esail run`, {label}: {esail_setting(ds)} "
                     f"| {spread(timing[label])} | {statistics.median(timing[label + ' compile']):.2f}, "
                     f"{statistics.median(timing[label + ' run']):.2f} "
                     f"| {spread(timing[label + ' in process'])} (a second `es.simulate`) "
                     f"| {ds.attrs['num_steps']} ({ds.attrs['num_rejected_steps']}) |")
    if chosen_rtol is None:
        lines.append(f"| esail_jax | no rtol of {args.rtols} met the contract | - | - | - | - |")
    if chosen:
        lines.append(f"| Exudyn | {describe(chosen)} | {spread(timing['exudyn'])} | - "
                     f"| {spread(timing['exudyn in process'])} (build + solve) "
                     f"| {int(round(args.duration * chosen['per_s']))} (4 evaluations each) |")
    else:
        lines.append(f"| Exudyn | no RK44 step of 1/({args.exudyn_steps}) s met the contract | - | - | - | - |")
    for g, info in galphas:
        lines.append(f"| Exudyn | {describe(g)} (its accuracy run, once) | - | - "
                     f"| {info['build_s'] + info['solve_s']:.2f} (build + solve) "
                     f"| {info['steps']}, {info['newton']} Newton iterations |")
    write_table(lines, args.out)


if __name__ == "__main__":
    main()
