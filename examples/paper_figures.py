"""Paper-style figures (Du, Zhu & Li, CNSNS 95 (2021) 105663) from esail_jax results.

Every ``fig*`` function takes ``xarray.Dataset`` results from
``esail_jax.simulate`` and returns a :class:`matplotlib.figure.Figure`; the
caller saves it (:func:`save`). Single-run figures (6, 7) take one Dataset;
comparison figures (9-12, 14-16) take a dict ``{label: Dataset}`` and overlay
the runs in the dict's order.

Conventions: time axes in hours, angles in degrees, everything else in SI
(Sun-distance increment in km). Body-frame vectors are drawn as three stacked
panels (x, y, z), because the spin component is orders of magnitude larger
than the transverse ones.

:data:`PAPER_FIGURES` lists, for each figure, the run names it needs (the
example TOML names) so that a driver can skip figures whose runs are missing.

Example::

    import esail_jax as es, paper_figures as pf
    ds = es.simulate(es.load_config("examples/no_thrust.toml"), progress=False)
    pf.save(pf.fig6(ds), "fig06.png")
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = [
    "PAPER_FIGURES",
    "fig6",
    "fig7",
    "fig9",
    "fig10",
    "fig11",
    "fig12",
    "fig14",
    "fig15",
    "fig16",
    "save",
]

AXES = ("x", "y", "z")
_STYLES = ("-", "--", "-.", ":")


# --------------------------------------------------------------------------
# Helpers


def _hours(ds):
    return ds["time"].values / 3600.0


def _runs(runs) -> dict:
    """``{label: Dataset}`` from a Dataset or a mapping."""
    if isinstance(runs, Mapping):
        return dict(runs)
    return {"": runs}


def _line(ax, ds, y, label, k):
    ax.plot(_hours(ds), y, _STYLES[k % len(_STYLES)], lw=1.2, label=label or None)


def _finish(ax, ylabel, xlabel=True, legend=True):
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel("time (h)")
    ax.grid(True, alpha=0.3)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small")


def _letter(ax, letter, text):
    ax.set_title(f"({letter}) {text}", loc="left", fontsize="medium")


def _scalar_panel(ax, runs, fn, ylabel, letter, title):
    for k, (label, ds) in enumerate(runs.items()):
        _line(ax, ds, fn(ds), label, k)
    _letter(ax, letter, title)
    _finish(ax, ylabel)


def _vector_panel(fig, cell, runs, var, symbol, unit, letter, title, scale=1.0):
    """Three stacked axes (x, y, z) of body-frame vector ``var`` in one grid cell."""
    sub = cell.subgridspec(3, 1, hspace=0.08)
    axes = []
    for i, comp in enumerate(AXES):
        ax = fig.add_subplot(sub[i], sharex=axes[0] if axes else None)
        for k, (label, ds) in enumerate(runs.items()):
            _line(ax, ds, ds[var].sel(axis=comp).values * scale, label, k)
        last = i == 2
        _finish(ax, f"{symbol}$_{{{comp}}}$ ({unit})", xlabel=last, legend=(i == 0))
        if not last:
            ax.tick_params(labelbottom=False)
        axes.append(ax)
    _letter(axes[0], letter, title)
    return axes


def _tension_panel(fig, cell, runs, letter):
    """Root tension of main tether 0 and max tension of aux tether 0 (stacked)."""
    has_aux = any(ds.sizes.get("aux", 0) > 0 for ds in runs.values())
    sub = cell.subgridspec(2 if has_aux else 1, 1, hspace=0.08)
    ax = fig.add_subplot(sub[0])
    for k, (label, ds) in enumerate(runs.items()):
        _line(ax, ds, ds["tension_main"].isel(tether=0).values, label, k)
    _letter(ax, letter, "tensions: main tether 0 (root), aux tether 0 (max)")
    _finish(ax, "main T$_0$ (N)", xlabel=not has_aux)
    if not has_aux:
        return [ax]
    ax2 = fig.add_subplot(sub[1], sharex=ax)
    ax.tick_params(labelbottom=False)
    for k, (label, ds) in enumerate(runs.items()):
        if ds.sizes.get("aux", 0):
            _line(ax2, ds, ds["tension_aux"].isel(aux=0).values, label, k)
    _finish(ax2, "aux T$_0$ (N)", legend=False)
    return [ax, ax2]


def _deg(name, **sel):
    return lambda ds: np.degrees(ds[name].isel(**sel).values if sel else ds[name].values)


def _sun_increment_km(ds):
    return ds["sun_distance_increment"].values / 1e3


def _figure(suptitle, rows, cols, size):
    fig = plt.figure(figsize=size, layout="constrained")
    fig.suptitle(suptitle)
    return fig, fig.add_gridspec(rows, cols)


def save(fig, path, dpi=120):
    """Write ``fig`` to ``path`` (PNG by suffix) and close it."""
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


# --------------------------------------------------------------------------
# Shared layouts


def attitude_figure(runs, suptitle):
    """Figs 6 / 9: Sun-distance increment, libration (tether 0), hub omega_b, omega_dot_b."""
    runs = _runs(runs)
    fig, gs = _figure(suptitle, 2, 2, (12, 9))
    _scalar_panel(fig.add_subplot(gs[0, 0]), runs, _sun_increment_km,
                  "$\\Delta R$ (km)", "a", "Sun-distance increment")
    _scalar_panel(fig.add_subplot(gs[0, 1]), runs, _deg("libration_angle", tether=0),
                  "libration angle (deg)", "b", "libration angle, main tether 0")
    _vector_panel(fig, gs[1, 0], runs, "hub_omega_b", "$\\omega_b$", "rad/s", "c",
                  "hub angular velocity (body frame)")
    _vector_panel(fig, gs[1, 1], runs, "hub_omega_dot_b", "$\\dot\\omega_b$", "rad/s$^2$", "d",
                  "hub angular acceleration (body frame)")
    return fig


def sail_state_figure(runs, suptitle, order=("tension", "spin", "nutation", "coning")):
    """Figs 7 / 12 / 16: tensions, spin rate, nutation angle, mean coning angle."""
    runs = _runs(runs)
    fig, gs = _figure(suptitle, 2, 2, (12, 9))
    cells = [gs[0, 0], gs[0, 1], gs[1, 0], gs[1, 1]]
    for letter, cell, what in zip("abcd", cells, order):
        if what == "tension":
            _tension_panel(fig, cell, runs, letter)
        elif what == "spin":
            _scalar_panel(fig.add_subplot(cell), runs, lambda ds: ds["spin_rate"].values,
                          "$\\omega_t$ (rad/s)", letter, "E-sail spin rate")
        elif what == "nutation":
            _scalar_panel(fig.add_subplot(cell), runs, _deg("nutation_angle"),
                          "nutation angle (deg)", letter, "nutation angle ($X_b$ to $n$)")
        elif what == "coning":
            _scalar_panel(fig.add_subplot(cell), runs, _deg("coning_angle_mean"),
                          "coning angle (deg)", letter, "mean coning angle")
        else:
            raise ValueError(f"unknown panel {what!r}")
    return fig


def thrust_figure(runs, suptitle):
    """Fig 10: resultant thrust, body-frame components."""
    runs = _runs(runs)
    fig, gs = _figure(suptitle, 1, 1, (9, 7))
    _vector_panel(fig, gs[0, 0], runs, "thrust_b", "$F$", "N", "a", "solar-wind thrust (body frame)")
    return fig


def centres_figure(runs, suptitle):
    """Figs 11 / 15: E-sail centre of mass r_cm_b and centre of thrust r_ct_b."""
    runs = _runs(runs)
    fig, gs = _figure(suptitle, 1, 2, (13, 7))
    _vector_panel(fig, gs[0, 0], runs, "r_cm_b", "$r_{cm}$", "m", "a", "centre of mass (body frame)")
    _vector_panel(fig, gs[0, 1], runs, "r_ct_b", "$r_{ct}$", "m", "b", "centre of thrust (body frame)")
    return fig


# --------------------------------------------------------------------------
# The paper's figures


def fig6(ds):
    """Fig 6 (section 3.1, no thrust): Sun distance, libration, hub omega_b, omega_dot_b."""
    return attitude_figure({"no thrust": ds}, "Fig 6 - no thrust, sail angle 0$^\\circ$, configuration II")


def fig7(ds):
    """Fig 7 (section 3.1, no thrust): tensions, spin rate, coning angle, nutation angle."""
    return sail_state_figure(
        {"no thrust": ds}, "Fig 7 - no thrust, sail angle 0$^\\circ$, configuration II",
        order=("tension", "spin", "coning", "nutation"),
    )


def fig9(runs):
    """Fig 9 (section 3.2): Fig 6's panels, sail angle 0 vs 30 deg."""
    return attitude_figure(runs, "Fig 9 - thrust on, sail angle 0$^\\circ$ vs 30$^\\circ$")


def fig10(runs):
    """Fig 10 (section 3.2): thrust_b components, sail angle 0 vs 30 deg."""
    return thrust_figure(runs, "Fig 10 - thrust in the body frame, sail angle 0$^\\circ$ vs 30$^\\circ$")


def fig11(runs):
    """Fig 11 (section 3.2): r_cm_b and r_ct_b, sail angle 0 vs 30 deg."""
    return centres_figure(runs, "Fig 11 - centre of mass and centre of thrust, sail angle 0$^\\circ$ vs 30$^\\circ$")


def fig12(runs):
    """Fig 12 (section 3.2): tensions, spin rate, nutation, coning, sail angle 0 vs 30 deg."""
    return sail_state_figure(runs, "Fig 12 - sail state, sail angle 0$^\\circ$ vs 30$^\\circ$")


def fig14(runs):
    """Fig 14 (section 3.3): Sun distance, libration, hub omega_b, thrust_b for Types I/II/III."""
    runs = _runs(runs)
    fig, gs = _figure("Fig 14 - configurations I / II / III, sail angle 30$^\\circ$", 2, 2, (12, 9))
    _scalar_panel(fig.add_subplot(gs[0, 0]), runs, _sun_increment_km,
                  "$\\Delta R$ (km)", "a", "Sun-distance increment")
    _scalar_panel(fig.add_subplot(gs[0, 1]), runs, _deg("libration_angle", tether=0),
                  "libration angle (deg)", "b", "libration angle, main tether 0")
    _vector_panel(fig, gs[1, 0], runs, "hub_omega_b", "$\\omega_b$", "rad/s", "c",
                  "hub angular velocity (body frame)")
    _vector_panel(fig, gs[1, 1], runs, "thrust_b", "$F$", "N", "d", "solar-wind thrust (body frame)")
    return fig


def fig15(runs):
    """Fig 15 (section 3.3): r_cm_b and r_ct_b for Types I/II/III."""
    return centres_figure(runs, "Fig 15 - centre of mass and centre of thrust, configurations I / II / III")


def fig16(runs):
    """Fig 16 (section 3.3): tensions, spin rate, nutation, coning for Types I/II/III."""
    return sail_state_figure(runs, "Fig 16 - sail state, configurations I / II / III")


# (file stem, builder, {legend label: run name}, single-run figure?)
PAPER_FIGURES = (
    ("fig06", fig6, {"no thrust": "no_thrust"}, True),
    ("fig07", fig7, {"no thrust": "no_thrust"}, True),
    ("fig09", fig9, {"$\\alpha$ = 0$^\\circ$": "sail_angle_0", "$\\alpha$ = 30$^\\circ$": "sail_angle_30"}, False),
    ("fig10", fig10, {"$\\alpha$ = 0$^\\circ$": "sail_angle_0", "$\\alpha$ = 30$^\\circ$": "sail_angle_30"}, False),
    ("fig11", fig11, {"$\\alpha$ = 0$^\\circ$": "sail_angle_0", "$\\alpha$ = 30$^\\circ$": "sail_angle_30"}, False),
    ("fig12", fig12, {"$\\alpha$ = 0$^\\circ$": "sail_angle_0", "$\\alpha$ = 30$^\\circ$": "sail_angle_30"}, False),
    ("fig14", fig14, {"Type I": "type_I", "Type II": "type_II", "Type III": "type_III"}, False),
    ("fig15", fig15, {"Type I": "type_I", "Type II": "type_II", "Type III": "type_III"}, False),
    ("fig16", fig16, {"Type I": "type_I", "Type II": "type_II", "Type III": "type_III"}, False),
)
