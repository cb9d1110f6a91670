"""The ``esail`` command line: run, sweep, sensitivity, tune, modes, plot, animate, check, resume.

Exit status: 0 on success, 2 on a bad command line or config (one line
``error: ...`` on stderr, no traceback), 1 on a numerical failure.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import warnings
from pathlib import Path

from esail_jax._runtime import threads
from esail_jax.config import Config, ConfigError, describe_faults, load_config, solver_choice

DEFAULT_OUTPUT = "esail_run.nc"

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """A user error reported as one ``error:`` line with exit status 2."""


def _error(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """The library's warnings (e.g. a derivative through slack transitions) as the CLI's one-line warnings."""
    _warn(str(message))


# --------------------------------------------------------------------------
# Shared steps


def _resolve_config(path: str | None, overrides: list[str]) -> Config:
    """The config from a TOML file (or the defaults) with --set overrides applied."""
    if path is None:
        cfg = Config()
    else:
        try:
            cfg = load_config(path)
        except OSError as err:
            raise UsageError(f"cannot read config '{path}': {err.strerror or err}") from None
    cfg = cfg.with_overrides(overrides)
    from esail_jax._model import solar_wind

    solar_wind.table(cfg)  # a wind series file is read and checked before anything compiles
    return cfg


def _report_warnings(cfg: Config) -> None:
    for message in cfg.warnings():
        _warn(message)


def _check_output_path(path: Path) -> None:
    """Refuse an output path that cannot be written, before any simulation."""
    folder = path.parent
    if path.is_dir():
        raise UsageError(f"cannot write output '{path}': it is a directory")
    if not folder.exists():
        raise UsageError(f"cannot write output '{path}': directory '{folder}' does not exist")
    if not folder.is_dir():
        raise UsageError(f"cannot write output '{path}': '{folder}' is not a directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write output '{path}': directory '{folder}' is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"cannot write output '{path}': the file is not writable")


# --------------------------------------------------------------------------
# Subcommands


def _cmd_check(args: argparse.Namespace) -> int:
    """Validate a config and print it fully resolved as TOML."""
    cfg = _resolve_config(args.config, args.set)
    _report_warnings(cfg)
    choice = solver_choice(cfg)
    sys.stdout.write(f"# integrated with {choice.method} at rtol {choice.rtol:g}, atol {choice.atol:g}, {choice.reason}\n")
    for line in describe_faults(cfg):
        sys.stdout.write(f"# {line}\n")
    if cfg.output.save_shape:
        sys.stdout.write(f"# {_shape_memory(cfg)}\n")
    sys.stdout.write(cfg.to_toml())
    return EXIT_OK


def _shape_memory(cfg: Config) -> str:
    """What ``output.save_shape`` adds to the result: floats per saved time, saved times, MB."""
    from esail_jax._io.variables import SHAPE, saved_floats
    from esail_jax._model.model import structure_from_config
    from esail_jax._solvers.integrate import save_times

    structure = structure_from_config(cfg)
    n = len(save_times(cfg.output.duration, cfg.output.save_interval))
    shape, every = saved_floats(structure, SHAPE), saved_floats(structure)
    return (f"output.save_shape: {shape} floats at each of {n} saved times, {8 * shape * n / 1e6:.3g} MB "
            f"(the whole result {8 * every * n / 1e6:.3g} MB)")


def _cmd_run(args: argparse.Namespace) -> int:
    """Simulate one config and write the results as NetCDF."""
    threads.for_single_runs()
    cfg = _resolve_config(args.config, args.set)
    out = Path(args.output)
    _check_output_path(out)
    _report_warnings(cfg)

    from esail_jax._io import results  # noqa: F401  (imported now, not after an interruption)
    from esail_jax._drivers.simulate import simulate

    _log_to_stderr()
    ckpt = _checkpoint_path(out)
    ds = simulate(cfg, progress=cfg.output.progress and not args.no_progress, checkpoint=ckpt,
                  handle_signals=True)
    return _finish_run(ds, out, ckpt)


def _log_to_stderr() -> None:
    """Show the package's progress messages (INFO) on stderr."""
    import logging

    class Stderr(logging.StreamHandler):
        """Writes to whatever ``sys.stderr`` is at the time (not the stream of when it was made)."""

        @property
        def stream(self):
            return sys.stderr

        @stream.setter
        def stream(self, value):
            pass

    logger = logging.getLogger("esail_jax")
    if not logger.handlers:
        handler = Stderr()
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


def _checkpoint_path(out: Path) -> str:
    """Where the checkpoint of a run writing ``out`` goes: ``OUT.nc.ckpt``."""
    return str(out) + ".ckpt"


def _write_output(write, out: Path) -> None:
    """Call ``write()``, the command's output to ``out``; an OSError becomes an ``error:`` line (exit 2)."""
    try:
        write()
    except OSError as err:
        raise UsageError(f"cannot write output '{out}': {err.strerror or err}") from None


def _finish_run(ds, out: Path, ckpt: str) -> int:
    """Write a run's result, print its summary, and turn its status into an exit code."""
    from esail_jax._io.results import summary, write_dataset

    _write_output(lambda: write_dataset(ds, out), out)
    print(summary(ds))
    status = ds.attrs.get("status", "ok")
    if status != "ok":
        hint = f"; continue with: esail resume {ckpt}" if os.path.exists(ckpt) else ""
        _error(f"{status}: {ds.attrs.get('message', 'the run failed')} (partial results in '{out}'{hint})")
        return EXIT_FAILURE
    return EXIT_OK


def _split_cpu(text: str) -> None:
    """``--cpu-cores N|all``: the CPU as that many JAX devices (before anything starts JAX)."""
    from esail_jax._drivers.sweep.devices import use_cpu_cores

    try:
        count = None if text == "all" else int(text)
    except ValueError:
        raise UsageError(f"--cpu-cores {text!r}: expected a whole number >= 1 or 'all'") from None
    use_cpu_cores(count)  # ConfigError (exit 2) below 1, or once JAX has started


def _cmd_sweep(args: argparse.Namespace) -> int:
    """Run a batch of configs varying some keys (one compile) and write them as one NetCDF file."""
    from esail_jax.config import parse_vary

    if not args.vary:
        raise UsageError("at least one --vary section.key=v1,v2,... is required")
    if not args.output:
        raise UsageError("-o/--output OUT.nc is required")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise UsageError(f"--chunk-size = {args.chunk_size}: must be >= 1")
    if args.cpu_cores is not None:
        _split_cpu(args.cpu_cores)
    cfg = _resolve_config(args.config, args.set)
    vary: dict[str, list] = {}
    for text in args.vary:
        key, values = parse_vary(text)
        if key in vary:
            raise UsageError(f"--vary {key} is given twice")
        vary[key] = values
    out = Path(args.output)
    _check_output_path(out)
    _report_warnings(cfg)

    from esail_jax._io.results import write_dataset
    from esail_jax._drivers.sweep.driver import sweep

    ds = sweep(cfg, vary, zip=args.zip, chunk_size=args.chunk_size, cluster=args.cluster,
               progress=not args.no_progress, mode=args.mode, handle_signals=args.cluster is None)
    _write_output(lambda: write_dataset(ds, out), out)
    status = ds["status"].values
    failed = [i for i, s in enumerate(status) if s != "ok"]
    print(f"sweep: {len(status)} members ({ds.attrs['mode']}, chunk {ds.attrs['chunk_size']}, "
          f"{ds.attrs['devices']} devices) in {ds.attrs['wall_time']:.3g} s; {len(status) - len(failed)} ok -> '{out}'")
    if "interrupted_by" in ds.attrs:
        done = sum(s != "interrupted" for s in status)
        _error(f"interrupted by {ds.attrs['interrupted_by']}: {done} of {len(status)} members finished "
               f"(all results in '{out}')")
        return EXIT_FAILURE
    if failed:
        shown = "; ".join(f"member {i}: {status[i]} ({ds['message'].values[i]})" for i in failed[:5])
        more = f"; and {len(failed) - 5} more" if len(failed) > 5 else ""
        _error(f"{len(failed)} of {len(status)} sweep members failed: {shown}{more} (all results in '{out}')")
        return EXIT_FAILURE
    return EXIT_OK


_TUNE_OPTION_NAMES = {"steps": "--steps", "learning_rate": "--learning-rate", "objective_kwargs": "--effort-weight",
                      "params": "--params", "objective": "--objective", "optimizer": "--optimizer"}
_TUNE_OPTIONS = re.compile(rf"^({'|'.join(_TUNE_OPTION_NAMES)})\b(.)")


def _cmd_tune(args: argparse.Namespace) -> int:
    """Optimise continuous parameters against an objective; write the tuned TOML and a loss history."""
    import math

    from esail_jax._drivers.tune import OBJECTIVES, tune

    if not args.objective:
        raise UsageError(f"--objective is required ({', '.join(OBJECTIVES)})")
    if not args.params:
        raise UsageError("--params is required (comma-separated section.key names)")
    if not args.output:
        raise UsageError("-o/--output TUNED.toml is required")
    cfg = _resolve_config(args.config, args.set)
    out = Path(args.output)
    _check_output_path(out)
    history = Path(args.history) if args.history else out.with_suffix(".history.csv")
    _check_output_path(history)
    _report_warnings(cfg)
    kwargs = {"effort_weight": args.effort_weight} if args.effort_weight is not None else None

    def report(step, loss, values):
        shown = ", ".join(f"{k} = {v:.6g}" for k, v in values.items())
        print(f"step {step + 1:4d}  loss {loss:.6e}  {shown}", file=sys.stderr)

    try:
        result = tune(
            cfg, args.params, objective=args.objective, optimizer=args.optimizer, steps=args.steps,
            learning_rate=args.learning_rate, objective_kwargs=kwargs, callback=report, handle_signals=True,
        )
    except ConfigError as err:  # tune()'s own checks, in the command line's names
        raise ConfigError(_TUNE_OPTIONS.sub(lambda m: _TUNE_OPTION_NAMES[m[1]] + m[2], str(err), count=1)) from None
    _write_output(lambda: result.write(out, history), out)
    print(f"objective {result.objective}: {result.initial_loss:.6e} -> best {result.best_loss:.6e} "
          f"({len(result.history) - 1} {result.optimizer} steps)")
    for key in result.keys:
        print(f"{key} = {cfg[key]!r} -> {result.config[key]!r}")
    print(f"wrote {out} and {history}")
    if result.interrupted:
        _error(f"interrupted by {result.interrupted} after {len(result.history)} of {args.steps + 1} evaluations; "
               f"'{out}' holds the best iterate so far")
        return EXIT_FAILURE
    if not math.isfinite(result.final_loss):
        _error(f"the objective became non-finite (see {history})")
        return EXIT_FAILURE
    return EXIT_OK


def _cmd_sensitivity(args: argparse.Namespace) -> int:
    """Print the derivatives of an observable at given times with respect to config keys."""
    import json
    import math

    from esail_jax._drivers import gradients
    from esail_jax.config import SCHEMA
    from esail_jax._io.variables import UNITS

    of = [o.strip() for o in args.of.split(",") if o.strip()]
    wrt = [k.strip() for k in args.wrt.split(",") if k.strip()]
    at = _parse_times("--at", args.at)
    if not of or not wrt or not at:
        raise UsageError("--of, --at and --wrt each need at least one value")
    cfg = _resolve_config(args.config, args.set)
    for name in of:
        gradients.parse_observable(name)
    sens = gradients.sensitivity(cfg, of=of, at=at, wrt=wrt, mode=args.mode)
    jac = sens.normalized() if args.normalized else sens.jacobian
    if not all(math.isfinite(x) for x in sens.jacobian.ravel()):
        _warn("some derivatives are not finite")
    if args.json:
        if args.normalized:
            rows = {f"{o}@{t:g}": {w: float(jac[i, j, k]) for k, w in enumerate(sens.wrt)}
                    for i, o in enumerate(sens.of) for j, t in enumerate(sens.at)}
            body = next(iter(rows.values())) if len(rows) == 1 else rows
        else:
            body = sens.to_dict()
        body["slack_crossings"] = {"count": sens.slack_crossings, "first_time": sens.first_slack_crossing}
        print(json.dumps(body))
        return EXIT_OK
    for i, name in enumerate(sens.of):
        unit = UNITS.get(name.split(".")[0], "")
        for j, t in enumerate(sens.at):
            print(f"{name} at t = {t:g} s: {sens.value[i, j]:.10g} {unit}")
            for k, key in enumerate(sens.wrt):
                if args.normalized:
                    print(f"  d ln {name} / d ln {key} = {jac[i, j, k]:.6e}")
                    continue
                section, _, field = key.partition(".")
                punit = SCHEMA[section][field].units if field and field in SCHEMA.get(section, {}) else ""
                print(f"  d {name} / d {key} = {jac[i, j, k]:.6e} {unit} per {punit}".rstrip())
    return EXIT_OK


def _cmd_modes(args: argparse.Namespace) -> int:
    """Print the sail's lowest linear modes (and with --floquet its Floquet multipliers); write them as NetCDF."""
    if args.top < 1:
        raise UsageError(f"--top = {args.top}: must be >= 1")
    out = Path(args.output)
    _check_output_path(out)
    cfg = _resolve_config(args.config, args.set)
    from esail_jax._drivers import modes
    from esail_jax._io.results import write_dataset

    ds = modes.modes(cfg)
    shown = ds.where(~ds.label.str.startswith("rigid"), drop=True).isel(mode=slice(0, args.top))
    print(f"{ds.sizes['mode']} modes in the frame spinning at {ds.attrs['spin_rate']:.6g} rad/s "
          f"({int((ds.label.str.startswith('rigid')).sum())} rigid); the lowest {shown.sizes['mode']} others:")
    print(f"{'mode':>5} {'rad/s':>11} {'Hz':>11} {'period s':>10} {'damping':>9} {'harm':>4}  what moves")
    for k in range(shown.sizes["mode"]):
        row = shown.isel(mode=k)
        print(f"{int(row.mode):5d} {float(row.frequency):11.5g} {float(row.frequency_hz):11.4g} "
              f"{float(row.period):10.4g} {float(row.damping_ratio):9.2g} {int(row.harmonic):4d}  {str(row.label.values)}")
    if args.floquet:
        fl = modes.floquet(cfg)
        print(f"Floquet over {fl.attrs['periods']} x {fl.attrs['period']:.6g} s from the {fl.attrs['start']} start: "
              f"largest growth {fl.attrs['max_growth_rate']:.4g} 1/s ({'stable' if fl.attrs['stable'] else 'UNSTABLE'}; "
              f"modes above {fl.attrs['resolved_frequency']:.3g} rad/s are damped by the RK4 steps)")
        for k in range(min(args.top, fl.sizes["multiplier"])):
            row = fl.isel(multiplier=k)
            print(f"  |mu| = {float(row.magnitude):.6g}, growth {float(row.growth_rate):.4g} 1/s, "
                  f"e-folding {float(row.e_folding):.4g} s: {str(row.label.values)}")
        ds = ds.assign({f"floquet_{name}": fl[name] for name in ("magnitude", "growth_rate", "label")})
    write_dataset(ds, out)
    print(f"wrote {out}")
    return EXIT_OK


def _parse_times(option: str, text: str) -> list[float]:
    """Comma-separated times in seconds (finite, >= 0), or a UsageError naming ``option``."""
    try:
        times = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UsageError(f"{option} = {text!r}: expected times in seconds, e.g. 600 or 60,600") from None
    if any(not math.isfinite(t) or t < 0 for t in times):
        raise UsageError(f"{option} = {text!r}: times must be finite and >= 0")
    return times


def _load_shape_run(path: str):
    """One run file that saved its shapes, or a UsageError."""
    from esail_jax._io import plot, sail_view

    try:
        ds = plot.load_run(path)
        sail_view.require_shape(ds)
    except (plot.RunFileError, sail_view.NoShapeError) as err:
        raise UsageError(f"{path}: {err}") from None
    return ds


def _exaggeration(value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(f"--exaggerate = {value!r}: must be a number > 0")
    return value


def _cmd_shape(args: argparse.Namespace) -> int:
    """``esail plot RUN.nc --shape``: the sail in 3D at the chosen times, as PNGs."""
    from esail_jax._io import sail_view

    if len(args.run_files) != 1:
        raise UsageError(f"--shape draws one run; {len(args.run_files)} run files given")
    if args.figures or args.label:
        raise UsageError("--shape draws the sail itself; --figures and --label are for the time series")
    times = _parse_times("--at", args.at) if args.at else None
    ds = _load_shape_run(args.run_files[0])
    frames = sail_view.FRAMES if args.frame in (None, "both") else (args.frame,)
    exaggeration = _exaggeration(args.exaggerate)
    return _write_figures(args.output, args.run_files[0], lambda outdir: sail_view.save_shapes(
        ds, outdir, times, frames=frames, exaggeration=exaggeration, dpi=args.dpi))


def _write_figures(output: str | None, first_file: str, write) -> int:
    """Call ``write(outdir)`` for ``-o`` (default ``RUN_figures/``, named after ``first_file``) and print the
    paths it returns; a path that is not a directory, or an OSError, is a UsageError."""
    outdir = Path(output) if output else Path(f"{Path(first_file).stem}_figures")
    if outdir.exists() and not outdir.is_dir():
        raise UsageError(f"cannot write figures to '{outdir}': it is not a directory")
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        written = write(outdir)
    except OSError as err:
        raise UsageError(f"cannot write figures to '{outdir}': {err.strerror or err}") from None
    for path in written:
        print(path)
    return EXIT_OK


def _cmd_animate(args: argparse.Namespace) -> int:
    """``esail animate RUN.nc -o sail.gif|mp4``: the sail's 3D view over the run."""
    from esail_jax._io import plot

    for name, value in (("--frames", args.frames), ("--fps", args.fps), ("--dpi", args.dpi)):
        if not value > 0:
            raise UsageError(f"{name} = {value}: must be > 0")
    out = Path(args.output)
    ds = _load_shape_run(args.run_file)
    try:
        path = plot.animate(ds, out, frame=args.frame, frames=args.frames, fps=args.fps,
                            exaggeration=_exaggeration(args.exaggerate), dpi=args.dpi)
    except ValueError as err:
        raise UsageError(str(err)) from None
    except OSError as err:
        raise UsageError(f"cannot write '{out}': {err.strerror or err}") from None
    print(path)
    return EXIT_OK


def _cmd_plot(args: argparse.Namespace) -> int:
    """Draw the paper's figure set for one or more run files (overlaid) as PNGs (``--shape``: the sail)."""
    from esail_jax._io import plot

    if args.dpi <= 0:
        raise UsageError(f"--dpi = {args.dpi}: must be > 0")
    if args.shape:
        return _cmd_shape(args)
    for option, value in (("--at", args.at), ("--frame", args.frame), ("--exaggerate", args.exaggerate)):
        if value is not None:
            raise UsageError(f"{option} goes with --shape")
    files = args.run_files
    labels = args.label or None
    if labels is not None and len(labels) != len(files):
        raise UsageError(f"--label given {len(labels)} times for {len(files)} run files (give one per file)")
    wanted = None
    if args.figures:
        wanted = [name.strip() for name in args.figures.split(",") if name.strip()]
        known = [*plot.FIGURES, "overview"]
        for name in wanted:
            if name not in known:
                raise UsageError(f"--figures: unknown figure '{name}'; figures are {', '.join(known)}")
    try:
        runs = [plot.load_run(path) for path in files]  # every input checked before anything is written
    except plot.RunFileError as err:
        raise UsageError(str(err)) from None
    if labels is None:
        stems = [Path(path).stem for path in files]
        labels = stems if len(set(stems)) == len(stems) else [str(path) for path in files]
        if len(files) == 1:
            labels = [""]
    runs = plot.runs_of(runs, labels)
    if not any(ds.sizes.get("time", 0) for _, ds in runs):
        raise UsageError(f"nothing to plot: {', '.join(files)} has no saved times")
    return _write_figures(args.output, files[0],
                          lambda outdir: plot.figure_set(runs, outdir, figures=wanted, dpi=args.dpi))


def _cmd_resume(args: argparse.Namespace) -> int:
    """Continue an interrupted run from its checkpoint."""
    threads.for_single_runs()
    ckpt = Path(args.checkpoint)
    if not ckpt.is_file():
        raise UsageError(f"cannot read checkpoint '{ckpt}': no such file")
    name = str(ckpt)
    out = Path(args.output) if args.output else Path(name[: -len(".ckpt")] if name.endswith(".ckpt") else name + ".nc")
    _check_output_path(out)
    from esail_jax._drivers.simulate import resume

    _log_to_stderr()
    try:
        ds = resume(ckpt, progress=not args.no_progress, checkpoint=name, handle_signals=True)
    except (OSError, ValueError, KeyError) as err:
        raise UsageError(f"cannot resume from '{ckpt}': {err}") from None
    return _finish_run(ds, out, name)


# --------------------------------------------------------------------------
# Parser


def _add_set(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override one config key (repeatable)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one subparser per subcommand."""
    parser = argparse.ArgumentParser(
        prog="esail", description="Rigid-flexible dynamics of an electric solar wind sail.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="simulate one config")
    run.add_argument("config", nargs="?", metavar="CONFIG", help="TOML config (default: the paper's case)")
    run.add_argument("-o", "--output", default=DEFAULT_OUTPUT, metavar="OUT.nc",
                     help=f"NetCDF output file (default: {DEFAULT_OUTPUT})")
    _add_set(run)
    run.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    run.set_defaults(func=_cmd_run)

    sweep = sub.add_parser("sweep", help="run a batch varying some keys (one compile)")
    sweep.add_argument("config", metavar="CONFIG")
    sweep.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                       help="a key and its values (repeatable; Cartesian product unless --zip)")
    sweep.add_argument("--zip", action="store_true", help="pair the --vary lists element by element")
    sweep.add_argument("--chunk-size", type=int, metavar="N", help="members integrated together on one device")
    sweep.add_argument("--cluster", metavar="ADDRESS", help="Dask scheduler address (pip install 'esail_jax[cluster]')")
    sweep.add_argument("--cpu-cores", metavar="N|all",
                       help="split the CPU into N devices (all: every core this process may use) and run a block on "
                            "each at once (default: one device; no effect on GPUs)")
    sweep.add_argument("--mode", choices=("shared", "independent"), default="shared",
                       help="one step size per chunk (fast, default) or per member")
    sweep.add_argument("-o", "--output", metavar="OUT.nc", help="NetCDF output file (required)")
    _add_set(sweep)
    sweep.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    sweep.set_defaults(func=_cmd_sweep)

    tune = sub.add_parser("tune", help="optimise parameters against an objective")
    tune.add_argument("config", metavar="CONFIG")
    tune.add_argument("--objective", metavar="NAME", help="spin_rate, nutation or sail_angle")
    tune.add_argument("--params", metavar="KEY,...", help="comma-separated section.key names to tune")
    tune.add_argument("-o", "--output", metavar="TUNED.toml", help="tuned config (TOML)")
    tune.add_argument("--optimizer", choices=("adam", "sgd", "lbfgs"), default="adam")
    tune.add_argument("--steps", type=int, default=20, help="optimizer steps (default: 20)")
    tune.add_argument("--learning-rate", type=float, default=0.05,
                      help="step in scaled coordinates (relative for positive keys; default: 0.05)")
    tune.add_argument("--effort-weight", type=float, default=None, help="spin_rate: control-effort weight")
    tune.add_argument("--history", metavar="HIST.csv", help="loss history (default: TUNED.history.csv)")
    _add_set(tune)
    tune.set_defaults(func=_cmd_tune)

    sens = sub.add_parser("sensitivity", help="derivatives of an observable with respect to config keys")
    sens.add_argument("config", metavar="CONFIG")
    sens.add_argument("--of", required=True, metavar="OBSERVABLE[.component]",
                      help="e.g. spin_rate, hub_omega_b.y, tension_main.0 (comma-separated for several)")
    sens.add_argument("--at", required=True, metavar="TIME", help="time(s) in s, comma-separated")
    sens.add_argument("--wrt", required=True, metavar="SECTION.KEY[,...]", help="config keys")
    sens.add_argument("--mode", choices=("reverse", "forward"), default="reverse",
                      help="reverse (checkpointed adjoint) or forward (jacfwd) mode")
    sens.add_argument("--normalized", action="store_true", help="print d ln obs / d ln p instead")
    sens.add_argument("--json", action="store_true", help='print one JSON object {"section.key": value}')
    _add_set(sens)
    sens.set_defaults(func=_cmd_sensitivity)

    modes_p = sub.add_parser("modes", help="the sail's linear modes about its spinning equilibrium")
    modes_p.add_argument("config", metavar="CONFIG", nargs="?", help="a TOML file (default: the paper's sail)")
    modes_p.add_argument("-o", "--output", default="esail_modes.nc", metavar="MODES.nc",
                         help="result file (default: esail_modes.nc)")
    modes_p.add_argument("--top", type=int, default=20, help="how many of the lowest non-rigid modes to print")
    modes_p.add_argument("--floquet", action="store_true",
                         help="also the Floquet multipliers over one period of the motion from the start")
    _add_set(modes_p)
    modes_p.set_defaults(func=_cmd_modes)

    plot = sub.add_parser("plot", help="draw the paper's figures for a run (several runs: overlaid)")
    plot.add_argument("run_files", nargs="+", metavar="RUN.nc",
                      help="result files; a sweep file overlays its members")
    plot.add_argument("-o", "--output", metavar="FIGDIR",
                      help="directory for the PNGs (default: RUN_figures, from the first file's name)")
    plot.add_argument("--label", action="append", default=[], metavar="LABEL",
                      help="legend label of each run file, in order (repeatable; default: file names)")
    plot.add_argument("--figures", metavar="NAME,...",
                      help="draw only these figures (default: all that the runs have, and overview)")
    plot.add_argument("--dpi", type=int, default=120, help="PNG resolution (default: 120)")
    plot.add_argument("--shape", action="store_true",
                      help="draw the sail itself in 3D (a run saved with output.save_shape = true)")
    plot.add_argument("--at", metavar="T,...", help="--shape: times in s (default: the last saved time)")
    plot.add_argument("--frame", choices=("hub", "inertial", "both"), default=None,
                      help="--shape: the hub frame, the inertial axes, or both (default: both)")
    plot.add_argument("--exaggerate", type=float, metavar="K",
                      help="--shape: multiply the tethers' deflection from their straight line by K "
                           "(default: a 1-2-5 factor showing the largest bow as 10%% of the span)")
    plot.set_defaults(func=_cmd_plot)

    anim = sub.add_parser("animate", help="the sail's 3D view over a run, as a GIF or MP4")
    anim.add_argument("run_file", metavar="RUN.nc", help="a result file saved with output.save_shape = true")
    anim.add_argument("-o", "--output", default="sail.gif", metavar="SAIL.gif|mp4",
                      help="animation file: .gif (Pillow) or .mp4 (ffmpeg); default: sail.gif")
    anim.add_argument("--frame", choices=("hub", "inertial"), default="hub", help="view frame (default: hub)")
    anim.add_argument("--frames", type=int, default=120, help="at most this many frames, evenly spread (default: 120)")
    anim.add_argument("--fps", type=float, default=12.0, help="frames per second (default: 12)")
    anim.add_argument("--exaggerate", type=float, metavar="K",
                      help="multiply the tethers' deflection by K (default: one 1-2-5 factor for all frames)")
    anim.add_argument("--dpi", type=int, default=90, help="frame resolution (default: 90)")
    anim.set_defaults(func=_cmd_animate)

    check = sub.add_parser("check", help="validate a config and print it resolved")
    check.add_argument("config", metavar="CONFIG")
    _add_set(check)
    check.set_defaults(func=_cmd_check)

    resume = sub.add_parser("resume", help="continue an interrupted run")
    resume.add_argument("checkpoint", metavar="CHECKPOINT", help="RUN.nc.ckpt written by an interrupted 'esail run'")
    resume.add_argument("-o", "--output", metavar="OUT.nc", help="result file (default: the checkpoint's run file)")
    resume.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    resume.set_defaults(func=_cmd_resume)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``esail`` console script; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return EXIT_OK if exit_.code is None else int(exit_.code)
    if args.command is None:
        parser.print_usage(sys.stderr)
        _error("a command is required (run, sweep, sensitivity, tune, modes, plot, animate, check, resume)")
        return EXIT_USAGE
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return args.func(args)
    except (ConfigError, UsageError) as err:
        _error(str(err))
        return EXIT_USAGE
    except KeyboardInterrupt:
        _error("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
