"""Figures of the linear modes (``es.modes``, ``es.campbell``, ``es.stability_map``), without pyplot.

Each function takes the Dataset its analysis returns and gives a
:class:`matplotlib.figure.Figure`; :func:`esail_jax._io.plot.save` writes it.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

__all__ = ["campbell_diagram", "mode_shape", "spectrum", "stability_figure"]

_LABELS = ("hub translation", "hub spin", "hub tilt", "main axial", "main in-plane", "main out-of-plane",
           "remote-unit bounce", "remote-unit in-plane", "remote-unit out-of-plane", "aux ring")


def _colour(label: str) -> str:
    """One colour per label of esail_jax._drivers.modes.GROUPS; grey for rigid motion."""
    if label not in _LABELS:
        return "0.6"
    return f"C{_LABELS.index(label)}"


def spectrum(ds: xr.Dataset, *, rigid: bool = False) -> Figure:
    """Every mode's frequency (rad/s, log scale) against its index, coloured by what moves."""
    keep = ds if rigid else ds.where(~ds.label.str.startswith("rigid"), drop=True)
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    labels = keep.label.values.astype(str)
    freq = keep.frequency.values
    for name in dict.fromkeys(labels):
        pick = labels == name
        ax.scatter(np.flatnonzero(pick), freq[pick], s=10, color=_colour(name), label=name)
    ax.set_yscale("log")
    ax.set_xlabel("mode (sorted by frequency)")
    ax.set_ylabel("frequency, rad/s (co-rotating frame)")
    ax.axhline(ds.attrs["spin_rate"], color="0.5", lw=0.8, ls="--")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("linear modes about the spinning equilibrium")
    return fig


def mode_shape(ds: xr.Dataset, mode: int) -> Figure:
    """One mode's main-tether displacements (real part) along each tether, per direction."""
    row = ds.sel(mode=mode)
    fig = Figure(figsize=(9, 3.2), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    nodes = ds.node.values
    for ax, direction in zip(axes, ds.direction.values):
        for k in ds.tether.values:
            ax.plot(nodes, row.main_shape_real.sel(tether=k, direction=direction), lw=0.8)
        ax.set_title(str(direction).replace("_", "-"))
        ax.set_xlabel("node (anchor = 0)")
    axes[0].set_ylabel("displacement / largest")
    fig.suptitle(f"mode {mode}: {float(row.frequency):.4g} rad/s, {row.label.values}, harmonic {int(row.harmonic)}")
    return fig


def campbell_diagram(c: xr.Dataset, *, max_frequency: float | None = None,
                     highlight: tuple[str, ...] = ("hub tilt", "hub spin")) -> Figure:
    """Branch frequencies against the varied key; twice the ``highlight`` branches' frequencies dotted and
    their flagged meetings marked (the principal parametric resonance of a hub mode)."""
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.add_subplot()
    x = c.value.values
    labels = c.label.values.astype(str)
    seen = set()
    for k in range(c.sizes["mode"]):
        f = c.frequency.values[:, k]
        if max_frequency is not None and f[0] > max_frequency:
            continue
        ax.plot(x, f, color=_colour(labels[k]), lw=0.8, label=None if labels[k] in seen else labels[k])
        seen.add(labels[k])
    for k in np.flatnonzero(np.isin(labels, highlight)):
        ax.plot(x, 2 * c.frequency.values[:, k], color=_colour(labels[k]), lw=1.0, ls=":",
                label=f"2 x {labels[k]}")
    for value, (low, high) in zip(c.resonance_value.values, c.resonance_modes.values):
        if labels[low] in highlight:
            v = int(np.argmin(np.abs(x - value)))
            ax.plot(x[v], 2 * c.frequency.values[v, low], "kx", ms=6)
    ax.set_xlabel(c.attrs["key"])
    ax.set_ylabel("frequency, rad/s")
    if max_frequency is not None:
        ax.set_ylim(0, max_frequency)
    ax.set_title("Campbell diagram (dotted: twice a hub mode; x: it meets another branch)")
    ax.legend(fontsize=7, ncol=2)
    return fig


def stability_figure(m: xr.Dataset, *, label: str | None = None) -> Figure:
    """The largest Floquet growth rate over two keys (of the multipliers of ``label``, default all), on a
    log scale; points at most the map's threshold grey."""
    from matplotlib.colors import LogNorm

    ka, kb = m.max_growth_rate.dims
    growth = m.max_growth_rate.values if label is None else m.growth_rate.sel(label=label).values
    threshold = m.attrs["threshold"]
    stable = growth <= threshold
    fig = Figure(figsize=(6.5, 5), layout="constrained")
    ax = fig.add_subplot()
    shown = np.where(stable, np.nan, growth)
    top = np.nanmax(shown) if np.any(~stable) else 10 * threshold
    mesh = ax.pcolormesh(m[kb].values, m[ka].values, shown, shading="nearest", cmap="magma_r",
                         norm=LogNorm(vmin=threshold, vmax=max(top, 10 * threshold)))
    ax.pcolormesh(m[kb].values, m[ka].values, np.where(stable, 1.0, np.nan), shading="nearest",
                  cmap="Greys", vmin=0, vmax=4)
    fig.colorbar(mesh, ax=ax, label="growth rate, 1/s")
    ax.set_xlabel(kb)
    ax.set_ylabel(ka)
    what = "every multiplier" if label is None else label
    ax.set_title(f"Floquet growth of {what} (grey: <= {threshold:g} 1/s)")
    return fig
