"""The paper's figure set for any esail_jax run: ``es.plot.*`` and ``esail plot``.

Everything here takes *runs*: one result ``xarray.Dataset`` (or a NetCDF
path), a list of them (overlaid, labelled by ``labels`` or file name), a
``{label: Dataset}`` mapping, or a sweep Dataset (one with a ``sweep``
dimension: each member becomes one overlaid run, labelled by the varied
keys). Figures are :class:`matplotlib.figure.Figure` objects built without
``pyplot``, so nothing opens a window and no backend is switched: PNGs are
rendered with Agg, and in Jupyter a returned figure displays inline.

Conventions: time in hours, angles in degrees, everything else in the
units of the result file (SI); body-frame vectors as three stacked panels
(x, y, z), because the spin component is orders of magnitude larger than the
transverse ones. Per-tether quantities show every tether for one run and
tether 0 for overlays (``tethers=`` chooses).

Main entry points::

    from esail_jax import plot as ep
    paths = ep.figure_set("run.nc", "figures/")          # one PNG per figure + overview.png
    fig = ep.figure("thrust", [ds0, ds30], labels=["0 deg", "30 deg"])
    fig = ep.overview(sweep_ds)
    fig = ep.spectrum(es.modes(cfg))                      # the linear modes (esail_jax._io.modes_plot)
    fig = ep.shape(ds, 3600.0)                            # the sail in 3D (esail_jax._io.sail_view)
    ep.animate(ds, "sail.gif")

:data:`FIGURES` lists the figures (name -> title, panels); :data:`PANELS`
the panels they are made of (each can be drawn into any grid cell with
:func:`draw`, which is how ``examples/paper_figures.py`` lays out the
paper's multi-panel figures). Optional figures (control, tether lengths)
are drawn only when a run has them: control effort that is non-zero
somewhere, tether lengths that change over time (deployment).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from .files import write_atomically
from .modes_plot import campbell_diagram, mode_shape, spectrum, stability_figure
from .sail_view import NoShapeError, animate, deflection_factor, save_shapes, shape
from .variables import UNITS

__all__ = [
    "FIGURES",
    "PANELS",
    "NoShapeError",
    "RunFileError",
    "animate",
    "available_figures",
    "deflection_factor",
    "campbell_diagram",
    "mode_shape",
    "spectrum",
    "stability_figure",
    "draw",
    "figure",
    "figure_set",
    "load_run",
    "overview",
    "runs_of",
    "save",
    "save_shapes",
    "shape",
]

AXES = ("x", "y", "z")
_STYLES = ("-", "--", "-.", ":")
_DEG = 180.0 / np.pi
_MAX_LEGEND = 12
_SECONDS_PER_HOUR = 3600.0


class RunFileError(ValueError):
    """A run file that cannot be plotted (missing, not NetCDF, no results); names the file."""


# --------------------------------------------------------------------------
# Runs


def load_run(path: str | os.PathLike) -> xr.Dataset:
    """Read a result file (NetCDF) fully into memory; raises :class:`RunFileError`."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"cannot read run file '{path}': no such file")
    if path.is_dir():
        raise RunFileError(f"cannot read run file '{path}': it is a directory")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            ds = ds.load()
    except Exception as err:  # h5py/xarray raise many kinds for a non-NetCDF file
        reason = getattr(err, "strerror", None) or (str(err).splitlines() or [type(err).__name__])[0]
        raise RunFileError(f"cannot read run file '{path}': not a NetCDF result file ({reason})") from None
    _check_run(ds, str(path))
    return ds


def _check_run(ds: xr.Dataset, name: str) -> None:
    if "time" not in ds.dims:
        raise RunFileError(f"run '{name}' has no 'time' dimension: not an esail_jax result")
    if not any(v in ds for v in UNITS):
        raise RunFileError(f"run '{name}' holds none of the esail_jax result variables")


class _Runs(list):
    """An already normalised list of ``(label, Dataset)``."""


def runs_of(runs: Any, labels: Sequence[str] | None = None) -> list[tuple[str, xr.Dataset]]:
    """Normalise *runs* to a list of ``(label, Dataset)``.

    Accepts a Dataset, a path, a sequence of Datasets/paths or a
    ``{label: Dataset or path}`` mapping; a Dataset with a ``sweep``
    dimension is split into its members. ``labels`` (one per given run)
    replaces the default labels: '' for a single Dataset, the file name for
    a path, ``run i`` otherwise, the varied values for sweep members.
    """
    if isinstance(runs, _Runs) and labels is None:
        return runs
    if isinstance(runs, (xr.Dataset, str, os.PathLike)):  # (a Dataset is a Mapping too)
        items = [(None, runs)]
    elif isinstance(runs, Mapping):
        items = list(runs.items())
    else:
        items = [(None, r) for r in runs]
    if labels is not None:
        labels = list(labels)
        if len(labels) != len(items):
            raise ValueError(f"{len(labels)} labels for {len(items)} runs")
        items = [(lab, r) for lab, (_, r) in zip(labels, items)]
    several = len(items) > 1
    out = _Runs()
    for k, (label, run) in enumerate(items):
        if isinstance(run, (str, os.PathLike)):
            ds = load_run(run)
            default = Path(run).stem
        elif isinstance(run, xr.Dataset):
            ds = run
            _check_run(ds, label or f"run {k + 1}")
            default = f"run {k + 1}" if several else ""
        else:
            raise TypeError(f"a run must be an xarray.Dataset or a path, got {type(run).__name__}")
        label = default if label is None else str(label)
        if "sweep" in ds.dims:
            out += [(f"{label}: {m}" if label else m, member) for m, member in _sweep_members(ds)]
        else:
            out.append((label, ds))
    return out


def _sweep_members(ds: xr.Dataset) -> list[tuple[str, xr.Dataset]]:
    """``(label, member Dataset)`` for each index of the ``sweep`` dimension."""
    n = ds.sizes["sweep"]
    varied = [c for c in ds.coords if c != "sweep" and ds[c].dims == ("sweep",)]
    index = ds["sweep"].values if "sweep" in ds.coords else np.arange(n)
    members = []
    for i in range(n):
        parts = [f"{c}={_fmt(ds[c].values[i])}" for c in varied]
        if not parts:
            parts = [f"sweep {_fmt(index[i])}"]
        label = ", ".join(parts)
        status = _fmt(ds["status"].values[i]) if "status" in ds and ds["status"].dims == ("sweep",) else "ok"
        if status != "ok":  # a failed member is drawn up to where it stopped, and says so
            label = f"{label} [{status}]"
        members.append((label, ds.isel(sweep=i)))
    return members


def _fmt(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):g}"
    if isinstance(value, bytes):
        return value.decode()
    return str(value)


# --------------------------------------------------------------------------
# Values and units


def _has(ds: xr.Dataset, var: str) -> bool:
    """Whether ``ds`` holds ``var`` with data (every non-time dimension non-empty)."""
    return var in ds and all(ds.sizes[d] > 0 for d in ds[var].dims if d != "time")


def _nonzero(ds: xr.Dataset, var: str) -> bool:
    if not _has(ds, var):
        return False
    v = np.asarray(ds[var].values, float)
    return bool(np.any(np.isfinite(v) & (v != 0)))


def _varies(ds: xr.Dataset, var: str) -> bool:
    if not _has(ds, var) or ds.sizes.get("time", 0) < 2:
        return False
    v = np.asarray(ds[var].values, float)
    v = v[np.all(np.isfinite(v.reshape(v.shape[0], -1)), axis=1)]
    return v.shape[0] > 1 and bool(np.any(v.max(axis=0) != v.min(axis=0)))


def _units(runs, var: str) -> str:
    for _, ds in runs:
        if var in ds and "units" in ds[var].attrs:
            return str(ds[var].attrs["units"])
    return UNITS.get(var, "")


def _display_unit(unit: str) -> str:
    """Units as printed on an axis: degrees for angles, superscripts."""
    if unit == "rad":
        return "deg"
    return unit.replace("^-1", "⁻¹").replace("^-2", "⁻²").replace("^-3", "⁻³").replace("^2", "²")


def _scaled(unit: str) -> float:
    return _DEG if unit == "rad" else 1.0


def _hours(ds: xr.Dataset) -> np.ndarray:
    return np.asarray(ds["time"].values, float) / _SECONDS_PER_HOUR


# --------------------------------------------------------------------------
# Drawing primitives


@dataclass(frozen=True)
class _Line:
    """One curve of one run: variable, selection, label suffix, multiplier."""

    var: str
    sel: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""
    scale: float = 1.0
    emphasis: bool = False  # drawn black and thicker for a single run (a mean over tethers)


def _tether_lines(ds, var, dim, tethers, name):
    n = ds.sizes.get(dim, 0)
    picked = range(n) if tethers is None else [i for i in tethers if i < n]
    return [_Line(var, {dim: i}, f"{name} {i}" if n > 1 else "") for i in picked]


def _colour(k: int, n: int):
    if n <= 10:
        return f"C{k % 10}"
    import matplotlib

    return matplotlib.colormaps["viridis"](k / max(n - 1, 1))


def _draw_lines(ax, runs, lines_of: Callable[[xr.Dataset], list[_Line]], scale: float = 1.0) -> int:
    """Draw every run's lines on ``ax``; colour by run when overlaying, else by line."""
    n_runs = len(runs)
    drawn = 0
    for r, (label, ds) in enumerate(runs):
        lines = [ln for ln in lines_of(ds) if _has(ds, ln.var)]
        t = _hours(ds)
        for k, ln in enumerate(lines):
            y = np.asarray(ds[ln.var].isel(**ln.sel).values, float) * scale * ln.scale
            width = 1.1
            if n_runs > 1:
                colour, style = _colour(r, n_runs), _STYLES[k % len(_STYLES)]
            elif ln.emphasis and len(lines) > 1:
                colour, style, width = "k", "-", 2.0
            else:
                colour, style = _colour(k, max(len(lines), 1)), "-"
            text = " ".join(p for p in (label, ln.label) if p) or None
            ax.plot(t, y, style, color=colour, lw=width, label=text)
            drawn += 1
    return drawn


def _finish(ax, ylabel: str, *, xlabel: bool = True, legend: bool = True) -> None:
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel("time (h)")
    else:
        ax.tick_params(labelbottom=False)
    ax.grid(True, alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()  # only lines with a label
    if legend and 0 < len(handles) <= _MAX_LEGEND:
        ax.legend(fontsize="small", ncol=2 if len(handles) > 6 else 1)


def _title(ax, title: str | None) -> None:
    if title:
        ax.set_title(title, loc="left", fontsize="medium")


def _single(fig, cell, runs, lines_of, quantity, unit, title, scale=None):
    """One axes in ``cell`` with the runs' lines of one quantity."""
    ax = fig.add_subplot(cell)
    _draw_lines(ax, runs, lines_of, _scaled(unit) if scale is None else scale)
    _finish(ax, f"{quantity} ({_display_unit(unit)})")
    _title(ax, title)
    return [ax]


def _stacked(fig, cell, runs, parts, title):
    """Axes stacked vertically in ``cell``, sharing time; ``parts`` = (lines_of, ylabel, scale)."""
    sub = cell.subgridspec(len(parts), 1, hspace=0.08)
    axes = []
    for i, (lines_of, ylabel, scale) in enumerate(parts):
        ax = fig.add_subplot(sub[i], sharex=axes[0] if axes else None)
        _draw_lines(ax, runs, lines_of, scale)
        _finish(ax, ylabel, xlabel=i == len(parts) - 1, legend=i == 0)
        axes.append(ax)
    _title(axes[0], title)
    return axes


def _vector(fig, cell, runs, var, symbol, title):
    """Body-frame vector ``var``: x, y, z stacked; ``symbol`` is mathtext with ``#`` for the axis."""
    unit = _units(runs, var)
    parts = [
        (lambda ds, i=i: [_Line(var, {"axis": i})], f"{symbol.replace('#', c)} ({_display_unit(unit)})",
         _scaled(unit))
        for i, c in enumerate(AXES)
    ]
    return _stacked(fig, cell, runs, parts, title)


# --------------------------------------------------------------------------
# Panels


@dataclass(frozen=True)
class Panel:
    """A panel: what it needs, whether a run has it, how to draw it into a grid cell.

    ``draw(fig, cell, runs, tethers, title) -> list of Axes``;
    ``present(ds)`` says whether ``ds`` has something to show.
    """

    title: str
    needs: tuple[str, ...]
    draw: Callable[..., list]
    optional: bool = False
    present: Callable[[xr.Dataset], bool] | None = None

    def available(self, runs) -> bool:
        test = self.present or (lambda ds: any(_has(ds, v) for v in self.needs))
        return any(test(ds) for _, ds in runs)


def _sun_distance(fig, cell, runs, tethers, title):
    values = [np.abs(ds["sun_distance_increment"].values) for _, ds in runs if _has(ds, "sun_distance_increment")]
    big = any(v.size and np.nanmax(v) >= 1e3 for v in values)
    scale, unit = (1e-3, "km") if big else (1.0, "m")
    return _single(fig, cell, runs, lambda ds: [_Line("sun_distance_increment")],
                   "Sun-distance increment ΔR", unit, title, scale)


def _per_tether(var, quantity, dim="tether", name="tether"):
    def draw(fig, cell, runs, tethers, title):
        return _single(fig, cell, runs, lambda ds: _tether_lines(ds, var, dim, tethers, name),
                       quantity, _units(runs, var), title)
    return draw


def _scalar(var, quantity):
    def draw(fig, cell, runs, tethers, title):
        return _single(fig, cell, runs, lambda ds: [_Line(var)], quantity, _units(runs, var), title)
    return draw


def _vector_panel(var, symbol):
    def draw(fig, cell, runs, tethers, title):
        return _vector(fig, cell, runs, var, symbol, title)
    return draw


def _components(var, comps, symbol, quantity):
    """Some components of a body-frame vector on one axes (compact, for the overview)."""
    def draw(fig, cell, runs, tethers, title):
        def lines(ds):
            return [_Line(var, {"axis": AXES.index(c)}, symbol.replace("#", c) if len(comps) > 1 else "")
                    for c in comps]
        name = quantity if len(comps) > 1 else f"{quantity} {symbol.replace('#', comps[0])}"
        return _single(fig, cell, runs, lines, name, _units(runs, var), title)
    return draw


def _spin_rates(fig, cell, runs, tethers, title):
    def lines(ds):
        return [_Line("spin_rate", label=r"$\omega_t$ (sail)"), _Line("hub_spin_rate", label=r"$\omega_c$ (hub)")]
    return _single(fig, cell, runs, lines, "spin rate", _units(runs, "spin_rate"), title)


def _coning(fig, cell, runs, tethers, title):
    def lines(ds):
        per = _tether_lines(ds, "coning_angle", "tether", None, "tether") if tethers is None else []
        return per + [_Line("coning_angle_mean", label="mean" if per else "", emphasis=True)]
    return _single(fig, cell, runs, lines, "coning angle", _units(runs, "coning_angle_mean"), title)


def _tension(var, dim, name, quantity):
    return _per_tether(var, quantity, dim, name)


PANELS: dict[str, Panel] = {
    "sun_distance": Panel("Sun-distance increment", ("sun_distance_increment",), _sun_distance),
    "libration": Panel("libration angle", ("libration_angle",),
                       _per_tether("libration_angle", "libration angle")),
    "hub_omega": Panel("hub angular velocity (body frame)", ("hub_omega_b",),
                       _vector_panel("hub_omega_b", r"$\omega_#$")),
    "hub_omega_dot": Panel("hub angular acceleration (body frame)", ("hub_omega_dot_b",),
                           _vector_panel("hub_omega_dot_b", r"$\dot\omega_#$")),
    "thrust": Panel("solar-wind thrust (body frame)", ("thrust_b",), _vector_panel("thrust_b", r"$F_#$")),
    "hub_omega_transverse": Panel("hub transverse angular velocity (body frame)", ("hub_omega_b",),
                                  _components("hub_omega_b", "yz", r"$\omega_#$", "hub rate")),
    "thrust_axial": Panel("thrust along the hub axis Xb", ("thrust_b",),
                          _components("thrust_b", "x", r"$F_#$", "thrust")),
    "r_ct_transverse": Panel("centre of thrust, spin-plane components", ("r_ct_b",),
                             _components("r_ct_b", "yz", r"$r_{ct,#}$", "centre of thrust")),
    "r_cm": Panel("E-sail centre of mass (body frame)", ("r_cm_b",), _vector_panel("r_cm_b", r"$r_{cm,#}$")),
    "r_ct": Panel("centre of thrust (body frame)", ("r_ct_b",), _vector_panel("r_ct_b", r"$r_{ct,#}$")),
    "torque_thrust": Panel("thrust torque (r_ct - r_cm) x F (body frame)", ("torque_thrust_b",),
                           _vector_panel("torque_thrust_b", r"$\tau_{F,#}$")),
    "torque_tension": Panel("tension torque Σ r_i x T_i (body frame)", ("torque_tension_b",),
                            _vector_panel("torque_tension_b", r"$\tau_{T,#}$")),
    "tension_main": Panel("main tether root tension", ("tension_main",),
                          _tension("tension_main", "tether", "tether", "main tension")),
    "tension_aux": Panel("auxiliary tether tension (max along each)", ("tension_aux",),
                         _tension("tension_aux", "aux", "aux", "aux tension")),
    "spin_rates": Panel(r"spin rates: sail $\omega_t$ and hub $\omega_c$", ("spin_rate", "hub_spin_rate"), _spin_rates),
    "nutation": Panel("nutation angle (hub Xb to n)", ("nutation_angle",),
                      _scalar("nutation_angle", "nutation angle")),
    "coning": Panel("coning angle", ("coning_angle", "coning_angle_mean"), _coning),
    "sail_angle": Panel("sail angle (n to the sun line)", ("sail_angle",), _scalar("sail_angle", "sail angle")),
    "control_torque": Panel("hub control torque about Xb", ("control_torque",),
                            _scalar("control_torque", "control torque"), optional=True,
                            present=lambda ds: _nonzero(ds, "control_torque")),
    "control_force": Panel("remote-unit control force", ("control_force",),
                           _per_tether("control_force", "control force"), optional=True,
                           present=lambda ds: _nonzero(ds, "control_force")),
    "tether_length_main": Panel("deployed main tether length", ("tether_length_main",),
                                _per_tether("tether_length_main", "main tether length"), optional=True,
                                present=lambda ds: _varies(ds, "tether_length_main")),
    "tether_length_aux": Panel("auxiliary tether length", ("tether_length_aux",),
                               _per_tether("tether_length_aux", "aux tether length", "aux", "aux"),
                               optional=True, present=lambda ds: _varies(ds, "tether_length_aux")),
}


def draw(fig: Figure, cell, name: str, runs, *, labels=None, tethers=None, title: str | None = None) -> list:
    """Draw panel ``name`` of :data:`PANELS` into grid cell ``cell`` of ``fig``; returns its axes.

    ``title=None`` uses the panel's title; ``''`` draws none. ``tethers``:
    indices of the per-tether lines (default: all for one run, 0 for several).
    """
    runs = runs_of(runs, labels)
    panel = PANELS[name]
    return panel.draw(fig, cell, runs, _tethers(runs, tethers), panel.title if title is None else title)


def _tethers(runs, tethers):
    if tethers is not None:
        return [int(i) for i in np.atleast_1d(tethers)]
    return None if len(runs) == 1 else [0]


# --------------------------------------------------------------------------
# Figures


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the set: title, panels, arrangement (``'column'`` or ``'row'``), size."""

    title: str
    panels: tuple[str, ...]
    arrange: str = "column"
    size: tuple[float, float] = (8.0, 4.5)
    paper: str = ""


FIGURES: dict[str, FigureSpec] = {
    "sun_distance": FigureSpec("Sun-distance increment", ("sun_distance",), paper="Fig 6a, 9a"),
    "libration": FigureSpec("Libration angle", ("libration",), paper="Fig 6b, 9b"),
    "hub_omega": FigureSpec("Hub angular velocity", ("hub_omega",), size=(8, 7), paper="Fig 6c, 9c"),
    "hub_omega_dot": FigureSpec("Hub angular acceleration", ("hub_omega_dot",), size=(8, 7), paper="Fig 6d, 9d"),
    "thrust": FigureSpec("Thrust in the body frame", ("thrust",), size=(8, 7), paper="Fig 10"),
    "centres": FigureSpec("Centre of mass and centre of thrust", ("r_cm", "r_ct"), "row", (13, 7), "Fig 11, 15"),
    "torques": FigureSpec("Disturbance torques", ("torque_thrust", "torque_tension"), "row", (13, 7), "Fig 3"),
    "tensions": FigureSpec("Tether tensions", ("tension_main", "tension_aux"), size=(8, 7), paper="Fig 7a, 12a"),
    "spin_rates": FigureSpec("Spin rates", ("spin_rates",), paper="Fig 7b, 12b"),
    "nutation": FigureSpec("Nutation angle", ("nutation",), paper="Fig 7d, 12c"),
    "coning": FigureSpec("Coning angle", ("coning",), paper="Fig 7c, 12d"),
    "sail_angle": FigureSpec("Sail angle", ("sail_angle",), paper="Fig 8"),
    "control": FigureSpec("Control effort", ("control_torque", "control_force"), size=(8, 7), paper="Fig 18-19"),
    "tether_lengths": FigureSpec("Tether lengths", ("tether_length_main", "tether_length_aux"),
                                 size=(8, 7), paper="Fig 19b"),
}

_OVERVIEW = ("sun_distance", "libration", "spin_rates", "hub_omega_transverse", "thrust_axial",
             "r_ct_transverse", "tension_main", "tension_aux", "nutation", "coning", "control_torque",
             "tether_length_main")


def available_figures(runs, labels=None) -> list[str]:
    """Names of the :data:`FIGURES` that have something to show for these runs."""
    runs = runs_of(runs, labels)
    return [name for name, spec in FIGURES.items() if any(PANELS[p].available(runs) for p in spec.panels)]


def _new_figure(size, title, runs) -> Figure:
    fig = Figure(figsize=size, layout="constrained")
    named = [label for label, _ in runs if label]
    if len(runs) == 1 and named:
        title = f"{title} — {named[0]}"
    elif len(runs) > 1:
        title = f"{title} — {len(runs)} runs"
    failed = [str(ds.attrs["status"]) for _, ds in runs if ds.attrs.get("status", "ok") != "ok"]
    if len(runs) == 1 and failed:
        title = f"{title} (run status: {failed[0]})"
    fig.suptitle(title)
    return fig


def figure(name: str, runs, *, labels=None, tethers=None) -> Figure:
    """Figure ``name`` of :data:`FIGURES` for the runs (overlaid); raises ValueError if nothing to show."""
    if name not in FIGURES:
        raise ValueError(f"unknown figure {name!r}; figures are {', '.join(FIGURES)}")
    runs = runs_of(runs, labels)
    spec = FIGURES[name]
    panels = [p for p in spec.panels if PANELS[p].available(runs)]
    if not panels:
        raise ValueError(f"figure {name!r}: the runs hold none of {', '.join(_needs(spec))}")
    title = f"{spec.title} (paper {spec.paper})" if spec.paper else spec.title
    fig = _new_figure(spec.size, title, runs)
    shape = (1, len(panels)) if spec.arrange == "row" else (len(panels), 1)
    grid = fig.add_gridspec(*shape)
    picked = _tethers(runs, tethers)
    for i, p in enumerate(panels):
        PANELS[p].draw(fig, grid[i], runs, picked, PANELS[p].title if len(panels) > 1 else "")
    return fig


def _needs(spec: FigureSpec) -> list[str]:
    return [v for p in spec.panels for v in PANELS[p].needs]


def overview(runs, *, labels=None) -> Figure:
    """One figure with the key panels (tether 0 only for per-tether quantities, hub and thrust x, y, z)."""
    runs = runs_of(runs, labels)
    panels = [p for p in _OVERVIEW if PANELS[p].available(runs)]
    if not panels:
        raise ValueError("overview: the runs hold none of the esail_jax result variables")
    cols = 3 if len(panels) > 4 else max(len(panels), 1)
    rows = -(-len(panels) // cols)
    fig = _new_figure((5.0 * cols, 3.6 * rows + 0.6), "Overview", runs)
    grid = fig.add_gridspec(rows, cols)
    for i, p in enumerate(panels):
        PANELS[p].draw(fig, grid[i // cols, i % cols], runs, [0], PANELS[p].title)
    return fig


def save(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG at ``path`` atomically (temporary file, then rename); returns the path."""
    return write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


def figure_set(runs, outdir: str | os.PathLike, *, labels=None, figures: Sequence[str] | None = None,
               dpi: int = 120, prefix: str = "", tethers=None) -> list[Path]:
    """Write one PNG per available figure and ``overview.png`` into ``outdir``; return the paths.

    ``figures`` restricts the set (names of :data:`FIGURES` and/or
    ``'overview'``); unavailable figures are skipped. ``outdir`` is created
    if missing.
    """
    runs = runs_of(runs, labels)
    if not any(ds.sizes.get("time", 0) for _, ds in runs):
        raise ValueError("nothing to plot: the runs have no saved times")
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    names = available_figures(runs)
    if figures is not None:
        unknown = [f for f in figures if f not in FIGURES and f != "overview"]
        if unknown:
            raise ValueError(f"unknown figure {unknown[0]!r}; figures are {', '.join(FIGURES)}, overview")
        names = [n for n in names if n in figures]
    written = []
    for name in names:
        written.append(save(figure(name, runs, tethers=tethers), outdir / f"{prefix}{name}.png", dpi))
    if (figures is None or "overview" in figures) and any(PANELS[p].available(runs) for p in _OVERVIEW):
        written.append(save(overview(runs), outdir / f"{prefix}overview.png", dpi))
    return written
