"""Numerical-failure checks on saved observables, the same for a single run and every sweep member.

A solve ends with a diffrax outcome (:data:`esail_jax._solvers.integrate.STATUS`:
``ok``, ``max_steps``, ``nonfinite``, ``failed``). On the host,
:func:`settle` then cuts the saved observables at the first non-finite
save and applies the config's rules (:class:`FailureMonitor`):

* a main tether whose ``tension_main_max`` is 0 (all its elements slack;
  with ``solver.tension_model = "smooth"``: at most the zero-strain ramp
  value ``EA w / 2``) at consecutive saved times spanning longer than
  ``solver.slack_time`` gives ``slack``;
* a ``constraint_residual`` above ``solver.constraint_tolerance`` gives
  ``constraint``.

With ``solver.on_failure = "flag"`` the run goes on and each condition is
recorded once (per tether / residual level) in :attr:`FailureMonitor.warnings`.
The monitor keeps its slack clocks between calls, so a run checked chunk by
chunk gives the verdict of one checked whole.
"""

from __future__ import annotations

import math

import numpy as np

from .._solvers.integrate import status_message


class FailureMonitor:
    """The failure rules of one run (or sweep member) and what they have seen so far."""

    def __init__(self, cfg):
        sol = cfg.solver
        self.tolerance = sol.constraint_tolerance
        self.slack_time = sol.slack_time
        self.flag = sol.on_failure == "flag"
        self.slack_level = 0.0
        if sol.tension_model == "smooth":  # the smooth ramp carries EA w / 2 at zero strain
            mt = cfg.main_tether
            self.slack_level = 0.5 * mt.youngs_modulus * math.pi * mt.radius**2 * sol.smooth_strain_width
        self.slack_since = np.full(cfg.main_tether.count, np.nan)  # saved time each tether went slack; nan: taut
        self.warnings: list[str] = []
        self._flagged: set = set()

    def check(self, times, obs, stop=None):
        """``(index, status, message)`` of the first failure among the saved ``times``, or None.

        ``obs``: dict name -> (len(times), ...) numpy arrays. ``stop``
        (default: not flag mode) returns at the first failure; otherwise
        every condition is recorded in :attr:`warnings`, once.
        """
        stop = not self.flag if stop is None else stop
        tol, slack_time = self.tolerance, self.slack_time
        tmax, res = obs.get("tension_main_max"), obs.get("constraint_residual")
        for j, t in enumerate(times):
            found = []
            for level, name in enumerate(("position", "velocity") if res is not None else ()):
                if res[j, level] > tol:
                    found.append(("constraint", name, f"the {name}-level constraint residual (constraint_residual) "
                                  f"= {res[j, level]:.3g} exceeds solver.constraint_tolerance = {tol:g} at t = {t:.6g} s"))
            if slack_time is not None and tmax is not None:
                slack = tmax[j] <= self.slack_level
                since = self.slack_since
                since[:] = np.where(slack, np.where(np.isnan(since), t, since), np.nan)
                for i in np.nonzero(slack & (t - since > slack_time * (1 + 1e-12)))[0]:
                    found.append(("slack", int(i), f"main tether {i} went slack (tension_main_max = {tmax[j, i]:.3g} N: "
                                  f"all its elements untensioned) at t = {since[i]:.6g} s and is still slack at "
                                  f"t = {t:.6g} s, longer than solver.slack_time = {slack_time:g} s"))
            for kind, what, msg in found:
                if stop:
                    return j, kind, msg
                if (kind, what) not in self._flagged:
                    self._flagged.add((kind, what))
                    self.warnings.append(f"{kind}: {msg}")
        return None

    def annotate(self, ds):
        """Record the flagged conditions in ``ds.attrs['warnings']`` (and say so in an ``ok`` message)."""
        if self.warnings:
            ds.attrs["warnings"] = "\n".join(self.warnings)
            if ds.attrs["status"] == "ok":
                ds.attrs["message"] += f" with {len(self.warnings)} flagged condition(s) (attrs['warnings'])"
        return ds


def finite_rows(obs, n):
    """(n,) whether every observable is finite at each of the ``n`` saved times."""
    finite = np.ones(n, bool)
    for v in obs.values():
        v = np.asarray(v)
        finite &= np.all(np.isfinite(v), axis=tuple(range(1, v.ndim)))
    return finite


def settle(times, obs, status, t_end, duration, monitor):
    """How much of a piece of saved observables stands, and the outcome.

    Arguments:
        times: (k,) saved times (s) the solve reached; ``obs`` their observables.
        status: the solver outcome (a :data:`~esail_jax._solvers.integrate.STATUS` name).
        t_end, duration: where the solve stopped and where it was to end (s).
        monitor: the run's :class:`FailureMonitor`.

    Returns:
        ``(kept, status, message)``: the first ``kept`` saves stand (up to the
        first non-finite one, and up to and including the save that failed a
        rule); a non-finite observable in an ``ok`` solve is ``nonfinite``.
    """
    message = status_message(status, t_end, duration)
    finite = finite_rows(obs, len(times))
    kept = len(times) if finite.all() else int(np.argmin(finite))
    if kept < len(times) and status == "ok":
        bad = sorted(k for k, v in obs.items() if not np.all(np.isfinite(v[kept])))
        status, message = "nonfinite", f"non-finite observables ({', '.join(bad)}) from t = {times[kept]:.6g} s"
    hit = monitor.check(times[:kept], {k: v[:kept] for k, v in obs.items()})
    if hit is not None:
        j, status, message = hit
        kept = j + 1
    return kept, status, message
