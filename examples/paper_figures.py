"""Paper-style figures (Du, Zhu & Li, CNSNS 95 (2021) 105663) from esail_jax results.

Every ``fig*`` function takes ``xarray.Dataset`` results from
``es.simulate`` and returns a :class:`matplotlib.figure.Figure`; the
caller saves it (:func:`save`). Single-run figures (6, 7) take one Dataset;
comparison figures (9-12, 14-16) take a dict ``{label: Dataset}`` and overlay
the runs in the dict's order.

Conventions (those of `es.plot`, which draws every panel): time
axes in hours, angles in degrees, everything else in SI (Sun-distance
increment in m or km). Body-frame vectors are drawn as three stacked panels
(x, y, z), because the spin component is orders of magnitude larger than the
transverse ones. This module only arranges ``es.plot`` panels into the
paper's multi-panel layouts; ``esail plot RUN.nc`` draws the same panels one
figure per quantity.

:data:`PAPER_FIGURES` lists, for each figure, the run names it needs (the
example TOML names) so that a driver can skip figures whose runs are missing.

Example::

    import esail_jax as es, paper_figures as pf
    ds = es.simulate(es.load_config("examples/no_thrust.toml"), progress=False)
    pf.save(pf.fig6(ds), "fig06.png")
"""

from __future__ import annotations

from matplotlib.figure import Figure

from esail_jax import plot as ep

__all__ = [
    "PAPER_FIGURES",
    "attitude_figure",
    "centres_figure",
    "fig6",
    "fig7",
    "fig9",
    "fig10",
    "fig11",
    "fig12",
    "fig14",
    "fig15",
    "fig16",
    "sail_state_figure",
    "save",
    "thrust_figure",
]


# --------------------------------------------------------------------------
# Helpers


def _figure(suptitle, rows, cols, size):
    fig = Figure(figsize=size, layout="constrained")
    fig.suptitle(suptitle)
    return fig, fig.add_gridspec(rows, cols)


def _panel(fig, cell, name, runs, letter, title):
    """Panel ``name`` of es.plot in ``cell``, titled '(letter) title', tether 0 for per-tether data."""
    return ep.draw(fig, cell, name, runs, tethers=[0], title=f"({letter}) {title}")


def _tension_panel(fig, cell, runs, letter):
    """Root tension of main tether 0 and max tension of aux tether 0 (stacked)."""
    has_aux = ep.PANELS["tension_aux"].available(runs)
    sub = cell.subgridspec(2 if has_aux else 1, 1, hspace=0.08)
    axes = _panel(fig, sub[0], "tension_main", runs, letter, "tensions: main tether 0 (root), aux tether 0 (max)")
    if has_aux:
        axes += ep.draw(fig, sub[1], "tension_aux", runs, tethers=[0], title="")
        axes[0].set_xlabel("")
        axes[0].tick_params(labelbottom=False)
        axes[1].sharex(axes[0])
    return axes


def save(fig, path, dpi=120):
    """Write ``fig`` to ``path`` as PNG (atomically)."""
    ep.save(fig, path, dpi=dpi)


# --------------------------------------------------------------------------
# Shared layouts


def attitude_figure(runs, suptitle):
    """Figs 6 / 9: Sun-distance increment, libration (tether 0), hub omega_b, omega_dot_b."""
    runs = ep.runs_of(runs)
    fig, gs = _figure(suptitle, 2, 2, (12, 9))
    _panel(fig, gs[0, 0], "sun_distance", runs, "a", "Sun-distance increment")
    _panel(fig, gs[0, 1], "libration", runs, "b", "libration angle, main tether 0")
    _panel(fig, gs[1, 0], "hub_omega", runs, "c", "hub angular velocity (body frame)")
    _panel(fig, gs[1, 1], "hub_omega_dot", runs, "d", "hub angular acceleration (body frame)")
    return fig


_SAIL_PANELS = {
    "spin": ("spin_rates", "spin rates: sail $\\omega_t$, hub $\\omega_c$"),
    "nutation": ("nutation", "nutation angle ($X_b$ to $n$)"),
    "coning": ("coning", "mean coning angle"),
}


def sail_state_figure(runs, suptitle, order=("tension", "spin", "nutation", "coning")):
    """Figs 7 / 12 / 16: tensions, spin rates, nutation angle, mean coning angle."""
    runs = ep.runs_of(runs)
    fig, gs = _figure(suptitle, 2, 2, (12, 9))
    cells = [gs[0, 0], gs[0, 1], gs[1, 0], gs[1, 1]]
    for letter, cell, what in zip("abcd", cells, order):
        if what == "tension":
            _tension_panel(fig, cell, runs, letter)
        elif what in _SAIL_PANELS:
            name, title = _SAIL_PANELS[what]
            _panel(fig, cell, name, runs, letter, title)
        else:
            raise ValueError(f"unknown panel {what!r}")
    return fig


def thrust_figure(runs, suptitle):
    """Fig 10: resultant thrust, body-frame components."""
    runs = ep.runs_of(runs)
    fig, gs = _figure(suptitle, 1, 1, (9, 7))
    _panel(fig, gs[0, 0], "thrust", runs, "a", "solar-wind thrust (body frame)")
    return fig


def centres_figure(runs, suptitle):
    """Figs 11 / 15: E-sail centre of mass r_cm_b and centre of thrust r_ct_b."""
    runs = ep.runs_of(runs)
    fig, gs = _figure(suptitle, 1, 2, (13, 7))
    _panel(fig, gs[0, 0], "r_cm", runs, "a", "centre of mass (body frame)")
    _panel(fig, gs[0, 1], "r_ct", runs, "b", "centre of thrust (body frame)")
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
    runs = ep.runs_of(runs)
    fig, gs = _figure("Fig 14 - configurations I / II / III, sail angle 30$^\\circ$", 2, 2, (12, 9))
    _panel(fig, gs[0, 0], "sun_distance", runs, "a", "Sun-distance increment")
    _panel(fig, gs[0, 1], "libration", runs, "b", "libration angle, main tether 0")
    _panel(fig, gs[1, 0], "hub_omega", runs, "c", "hub angular velocity (body frame)")
    _panel(fig, gs[1, 1], "thrust", runs, "d", "solar-wind thrust (body frame)")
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
