"""The sail itself: its shape in 3D at chosen times, and an animation over a run.

Reads the node positions a run saves with ``output.save_shape = true``
(``node_position_b``/``node_position`` and the aux, cut and hub-frame
variables, docs/results.md). Tethers of kilometres bow by metres, so each
main tether is drawn with its deflection from its straight line (anchor to
remote unit, or to a cut end) multiplied by a stated factor; the chords,
the coning and the aux ring are drawn true to scale. Each figure has the
3D view (hub frame: ``Xb`` the hub's spin axis; or the inertial axes, with
the hub's axis and the Sun's direction) and the profile: every node's
height along ``Xb`` against its distance from the axis, where the coning
and the bow show at their true size.

Entry points: :func:`shape` (a :class:`matplotlib.figure.Figure`),
:func:`save_shapes` (``esail plot --shape``) and :func:`animate` (``esail
animate``: GIF with Pillow, MP4 through ffmpeg).
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from .files import write_atomically

__all__ = ["FRAMES", "NoShapeError", "animate", "deflection_factor", "require_shape", "save_shapes", "shape", "time_index"]

FRAMES = ("hub", "inertial")
"""The frames a view can be drawn in: the hub frame (co-rotating with the hub) or the inertial axes."""

SHOWN_BOW = 0.1
"""The default deflection factor shows the largest bow as about this fraction of the longest chord."""

_HOUR = 3600.0


class NoShapeError(ValueError):
    """A run that saved no node positions (``output.save_shape`` was off)."""


@dataclass(frozen=True)
class _Snapshot:
    """The sail at one saved time, in one frame: polylines (k, 3) m, marker points, the axis and the Sun."""

    main: list  # one (k, 3) polyline per main tether or cut part
    aux: list  # one (k, 3) polyline per aux tether
    units: np.ndarray  # (m, 3) remote units
    axis: np.ndarray  # (3,) the hub's spin axis (unit)
    sun: np.ndarray  # (3,) towards the Sun (unit)


def require_shape(ds: xr.Dataset) -> None:
    """Raise :class:`NoShapeError` unless ``ds`` is one run with saved node positions and saved times."""
    if "node_position_b" not in ds:
        raise NoShapeError("the run saved no node positions: run it with output.save_shape = true "
                           "(esail run CONFIG --set output.save_shape=true)")
    if ds.sizes.get("time", 0) == 0:
        raise NoShapeError("the run has no saved times")
    if "sweep" in ds.dims:
        raise NoShapeError("a sweep holds many sails: pick one member first (ds.isel(sweep=i))")


def time_index(ds: xr.Dataset, t: float | None) -> int:
    """The saved time nearest ``t`` (s; None: the last)."""
    times = ds["time"].values
    return len(times) - 1 if t is None else int(np.argmin(np.abs(times - t)))


def _pieces(ds: xr.Dataset, i: int, frame: str) -> tuple[list, list]:
    """The main-tether polylines (each (k, 3), anchor first) and aux polylines at saved time ``i``."""
    suffix = "_b" if frame == "hub" else ""
    nodes = ds[f"node_position{suffix}"].values[i]  # (m, Ne+1, 3)
    cuts = {}
    if "cut_place" in ds:
        ends = ds[f"cut_end_position{suffix}"].values[i]  # (c, 2, 3)
        for c, (tether, element, outer) in enumerate(ds["cut_place"].values[i]):
            if tether >= 0:
                cuts[int(tether)] = (int(element), ends[c], outer > 0)
    main = []
    for k, chain in enumerate(nodes):
        if k not in cuts:
            main.append(chain)
            continue
        e, (a, b), outer = cuts[k]
        main.append(np.vstack([chain[: e + 1], a]))
        main.append(np.vstack([b, chain[e + 1:]]) if outer else chain[e + 1:])
    aux = list(ds[f"aux_node_position{suffix}"].values[i]) if f"aux_node_position{suffix}" in ds else []
    return main, aux


def _bow(line: np.ndarray) -> np.ndarray:
    """Each point's offset (k, 3) from the straight line through the polyline's ends."""
    chord = line[-1] - line[0]
    c2 = chord @ chord
    if len(line) < 3 or c2 == 0.0:
        return np.zeros_like(line)
    s = (line - line[0]) @ chord / c2
    return line - (line[0] + s[:, None] * chord)


def deflection_factor(ds: xr.Dataset, indices: Sequence[int] | None = None) -> float:
    """The default factor for the tethers' deflection: a 1-2-5 number (at least 1) that shows the largest
    bow of the main tethers at the saved times ``indices`` (None: all) as ~:data:`SHOWN_BOW` of the longest chord."""
    require_shape(ds)
    indices = range(ds.sizes["time"]) if indices is None else indices
    bow = chord = 0.0
    for i in indices:
        for line in _pieces(ds, i, "hub")[0]:
            bow = max(bow, float(np.max(np.linalg.norm(_bow(line), axis=1))))
            chord = max(chord, float(np.linalg.norm(line[-1] - line[0])))
    if bow == 0.0 or chord == 0.0:
        return 1.0
    raw = SHOWN_BOW * chord / bow
    if raw <= 1.0:
        return 1.0
    decade = 10.0 ** math.floor(math.log10(raw))
    return max(step * decade for step in (1.0, 2.0, 5.0) if step * decade <= raw)


def _factor(ds: xr.Dataset, indices: Sequence[int], exaggeration: float | None) -> float:
    """``exaggeration`` (> 0), or :func:`deflection_factor` at the saved times ``indices`` where it is None."""
    factor = deflection_factor(ds, indices) if exaggeration is None else float(exaggeration)
    if not factor > 0:
        raise ValueError(f"exaggeration = {exaggeration!r}: must be > 0")
    return factor


def _snapshot(ds: xr.Dataset, i: int, frame: str, factor: float) -> _Snapshot:
    main, aux = _pieces(ds, i, frame)
    main = [line + (factor - 1.0) * _bow(line) for line in main]
    units = ds[f"node_position{'_b' if frame == 'hub' else ''}"].values[i][:, -1]
    a = ds["hub_frame"].values[i]  # columns: the body axes along the inertial axes
    sun = ds["sun_direction"].values[i]
    axis, sun = (np.array([1.0, 0.0, 0.0]), a.T @ sun) if frame == "hub" else (a[:, 0], sun)
    return _Snapshot(main, aux, units, axis, sun)


def _extent(snaps: Sequence[_Snapshot]) -> float:
    """Half the side (m) of a cube centred on the hub that holds every drawn point."""
    reach = [np.max(np.abs(np.vstack(s.main + s.aux + [s.units]))) for s in snaps]
    return 1.05 * max(max(reach), 1.0)


def _draw_3d(ax, snap: _Snapshot, half: float, frame: str) -> None:
    """The 3D view; in the hub frame ``(Yb, Zb, Xb)`` are drawn as ``(x, y, z)`` (the spin axis up)."""
    from matplotlib.ticker import FuncFormatter

    order, names = ((1, 2, 0), ("Yb", "Zb", "Xb")) if frame == "hub" else ((0, 1, 2), ("x", "y", "z"))

    def xyz(points):
        return [points[..., k] for k in order]

    ax.cla()
    for k, line in enumerate(snap.main):
        ax.plot(*xyz(line), color="C0", lw=1.2, label="main tethers" if k == 0 else None)
    for k, line in enumerate(snap.aux):
        ax.plot(*xyz(line), color="C2", lw=0.8, label="aux ring" if k == 0 else None)
    ax.scatter(*xyz(snap.units), color="C3", s=14, depthshade=False, label="remote units")
    ax.scatter([0.0], [0.0], [0.0], color="k", s=20, depthshade=False)
    arrow = 0.45 * half
    ax.plot(*xyz(np.stack([np.zeros(3), arrow * snap.axis])), color="k", lw=1.5, label="hub axis")
    ax.plot(*xyz(np.stack([np.zeros(3), arrow * snap.sun])), color="orange", lw=1.5, ls="--", label="to the Sun")
    km = FuncFormatter(lambda v, _: f"{v / 1e3:g}")
    for axis, set_lim, name in zip((ax.xaxis, ax.yaxis, ax.zaxis), (ax.set_xlim, ax.set_ylim, ax.set_zlim), names):
        set_lim(-half, half)
        axis.set_major_formatter(km)
        axis.set_label_text(f"{name} (km)")
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.view_init(*_view(snap.axis if frame == "inertial" else np.array([0.0, 0.0, 1.0])))
    ax.legend(loc="upper left", fontsize="small")


def _view(axis: np.ndarray, tilt: float = 60.0) -> tuple[float, float]:
    """Elevation and azimuth (deg) of a view ``tilt`` degrees from ``axis`` (3,), the spin plane seen obliquely."""
    across = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(across) < 1e-6:
        across = np.array([1.0, 0.0, 0.0])
    across = np.cross(across / np.linalg.norm(across), axis)
    d = np.cos(np.radians(tilt)) * axis + np.sin(np.radians(tilt)) * across / np.linalg.norm(across)
    return float(np.degrees(np.arcsin(np.clip(d[2], -1.0, 1.0)))), float(np.degrees(np.arctan2(d[1], d[0])))


def _draw_profile(ax, ds: xr.Dataset, i: int) -> None:
    """Height along Xb (m) against distance from the hub's axis (km), every node, true to scale."""
    ax.cla()
    main, aux = _pieces(ds, i, "hub")
    for k, line in enumerate(main):
        ax.plot(np.hypot(line[:, 1], line[:, 2]) / 1e3, line[:, 0], color="C0", lw=1.0, marker=".", ms=3,
                label="main tethers" if k == 0 else None)
    for k, line in enumerate(aux):
        ax.plot(np.hypot(line[:, 1], line[:, 2]) / 1e3, line[:, 0], color="C2", lw=0.8,
                label="aux ring" if k == 0 else None)
    ax.set_xlabel("distance from the hub's axis (km)")
    ax.set_ylabel("height along Xb (m)")
    ax.set_title("profile, true to scale (coning and bow)", fontsize="medium")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")


def _caption(ds: xr.Dataset, i: int, factor: float, frame: str) -> str:
    t = float(ds["time"].values[i])
    parts = [f"t = {t / _HOUR:.3f} h ({t:.0f} s)"]
    if "spin_rate" in ds:
        parts.append(f"spin {float(ds['spin_rate'].values[i]):.5f} rad/s")
    parts.append(f"{frame} frame")
    parts.append("tether deflection true to scale" if factor == 1.0 else f"tether deflection x {factor:g}")
    return " · ".join(parts)


def _check_frame(frame: str) -> None:
    if frame not in FRAMES:
        raise ValueError(f"frame = {frame!r}: must be one of {', '.join(FRAMES)}")


def shape(ds: xr.Dataset, t: float | None = None, *, frame: str = "hub", exaggeration: float | None = None) -> Figure:
    """The sail at the saved time nearest ``t`` (s; None: the last) in ``frame`` ('hub' or 'inertial'):
    the 3D view, main tethers' deflection times ``exaggeration`` (None: :func:`deflection_factor` at that
    time), and the profile. Raises ``ValueError`` for a run without saved shapes."""
    require_shape(ds)
    _check_frame(frame)
    i = time_index(ds, t)
    factor = _factor(ds, [i], exaggeration)
    snap = _snapshot(ds, i, frame, factor)
    fig = Figure(figsize=(12.0, 5.6), layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=(1.25, 1.0))
    _draw_3d(fig.add_subplot(grid[0], projection="3d"), snap, _extent([snap]), frame)
    _draw_profile(fig.add_subplot(grid[1]), ds, i)
    fig.suptitle(_caption(ds, i, factor, frame))
    return fig


def save_shapes(ds: xr.Dataset, outdir: str | os.PathLike, times: Sequence[float] | None = None, *,
                frames: Sequence[str] = FRAMES, exaggeration: float | None = None, dpi: int = 120) -> list[Path]:
    """Write ``shape_<frame>_<t>s.png`` into ``outdir`` for each of ``times`` (s; None: the last saved time)
    and each of ``frames``; return the paths."""
    require_shape(ds)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    for t in [None] if not times else times:
        at = float(ds["time"].values[time_index(ds, t)])
        for frame in frames:
            fig = shape(ds, at, frame=frame, exaggeration=exaggeration)
            path = outdir / f"shape_{frame}_{at:.0f}s.png"
            written.append(write_atomically(path, lambda tmp, fig=fig: fig.savefig(tmp, dpi=dpi, format="png")))
    return written


def _frame_indices(n_times: int, frames: int) -> list[int]:
    """``frames`` saved-time indices evenly spread over ``n_times`` (all of them if fewer)."""
    if frames < 1:
        raise ValueError(f"frames = {frames!r}: must be >= 1")
    if n_times <= frames:
        return list(range(n_times))
    return sorted({int(round(x)) for x in np.linspace(0, n_times - 1, frames)})


def _ffmpeg() -> str | None:
    """An ffmpeg executable: on PATH, else the one of the ``imageio-ffmpeg`` package if installed."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg.get_ffmpeg_exe()


def animate(ds: xr.Dataset, path: str | os.PathLike, *, frame: str = "hub", frames: int = 120, fps: float = 12.0,
            exaggeration: float | None = None, dpi: int = 90) -> Path:
    """Write the sail's 3D view over the run to ``path`` (``.gif``: Pillow; ``.mp4``: ffmpeg), one frame per
    saved time, at most ``frames`` of them evenly spread, each with its time stamp and spin rate; one
    deflection factor (None: :func:`deflection_factor` over the frames) and one extent for all frames."""
    import matplotlib
    from matplotlib import animation

    require_shape(ds)
    _check_frame(frame)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"animation file '{path}': must end in .gif or .mp4")
    if not fps > 0:
        raise ValueError(f"fps = {fps!r}: must be > 0")
    rc = {}
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        exe = _ffmpeg()
        if exe is None:
            raise ValueError(f"animation file '{path}': MP4 needs ffmpeg (on PATH, or pip install imageio-ffmpeg); "
                             "write a .gif instead")
        rc["animation.ffmpeg_path"] = exe
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    picked = _frame_indices(ds.sizes["time"], frames)
    factor = _factor(ds, picked, exaggeration)
    snaps = [_snapshot(ds, i, frame, factor) for i in picked]
    half = _extent(snaps)
    fig = Figure(figsize=(6.4, 6.4), layout="constrained")
    ax = fig.add_subplot(projection="3d")

    def write(tmp):
        with matplotlib.rc_context(rc), writer.saving(fig, tmp, dpi):
            for i, snap in zip(picked, snaps):
                _draw_3d(ax, snap, half, frame)
                fig.suptitle(_caption(ds, i, factor, frame), fontsize="small")
                writer.grab_frame()

    return write_atomically(path, write)
