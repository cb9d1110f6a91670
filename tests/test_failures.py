"""Numerical-failure checks of :func:`esail_jax._drivers.simulate` (esail_jax._drivers.failures): slack main
tether, constraint residual above tolerance, stop or flag.

Every run uses the structure and number of saved times of tests/test_dynamics.py
(4 tethers x 4 elements of 1 km, 2-element aux ring, 41 saves), so the solve
compiles once per pytest process.

The slack case is deterministic: the paper's unstretched start at 0.004 rad/s
with main tether 2 additionally contracting homogeneously towards the hub at
2e-3 1/s (2 m/s at its tip). Every element of that tether shortens, so its
strain is negative and its tension exactly zero until the centrifugal
acceleration (w^2 r) has undone the inward velocity, ~2 c / w^2 = 250 s later
(the aux ring shortens this somewhat), far beyond the 100 s run; the other three
tethers are taut from the first step (their tension is zero only at t = 0).
"""

import re

import numpy as np
import pytest
import xarray as xr

import esail_jax as es
from esail_jax._model import initial
from esail_jax._model.dynamics import State
from sails import small_sail

N_SAVES = 41
DURATION = 100.0
SLACK_TETHER = 2


def small_config(**overrides):
    """The test_dynamics structure, run for 100 s with 41 saves."""
    return small_sail(**{"output.duration": DURATION, "output.save_interval": DURATION / (N_SAVES - 1),
                         **overrides})


@pytest.fixture(scope="module")
def start():
    """The paper's unstretched spinning start. Every test passes its y0 explicitly, so all
    share one compiled solve (a y0 of None compiles another)."""
    model = es.model_from_config(small_config())
    structure, params = model.structure, model.params
    return initial.unstretched(es.assemble(structure, params))


@pytest.fixture(scope="module")
def slack_start(start):
    """:func:`start` with main tether SLACK_TETHER contracting homogeneously towards the hub."""
    ne = small_config().main_tether.elements
    cols = slice(4 + SLACK_TETHER * ne, 4 + (SLACK_TETHER + 1) * ne)
    return State(start.q, start.qd.at[:, cols].add(-2e-3 * (start.q[:, cols] - start.q[:, :1])))


def _time_in(message, label):
    """The number after ``label`` in ``message`` (e.g. 't = ' -> 22.5)."""
    found = re.findall(re.escape(label) + r"([-+0-9.eE]+) s", message)
    assert found, (label, message)
    return [float(x) for x in found]


def test_slack_main_tether_stops_the_run_naming_tether_and_time(slack_start):
    ds = es.simulate(small_config(**{"solver.slack_time": 20.0}), y0=slack_start)
    assert ds.attrs["status"] == "slack"
    msg = ds.attrs["message"]
    assert f"main tether {SLACK_TETHER} went slack" in msg and "tension_main_max" in msg
    assert "solver.slack_time = 20 s" in msg
    assert not any(f"main tether {i} " in msg for i in range(4) if i != SLACK_TETHER)
    went, now = _time_in(msg, "t = ")
    assert went == 0.0 and 20.0 < now <= 20.0 + DURATION / (N_SAVES - 1) + 1e-9
    # the part computed is kept, up to the save that failed; the tether was slack all along
    t = ds.time.values
    assert t[0] == 0.0 and t[-1] == pytest.approx(now) and ds.attrs["t_end"] == pytest.approx(now)
    assert np.all(ds.tension_main_max.values[:, SLACK_TETHER] == 0.0)
    assert np.all(np.delete(ds.tension_main_max.values[1:], SLACK_TETHER, axis=1) > 0.0)


def test_slack_clock_runs_across_checkpoint_chunks(slack_start, tmp_path):
    """Chunks of 10 s (shorter than slack_time) give the same stop, time and message."""
    ref = es.simulate(small_config(**{"solver.slack_time": 20.0}), y0=slack_start)
    ds = es.simulate(small_config(**{"solver.slack_time": 20.0, "output.checkpoint_interval": 10.0}),
                     y0=slack_start, checkpoint=tmp_path / "run.ckpt")
    assert ds.attrs["status"] == "slack" and ds.attrs["message"] == ref.attrs["message"]
    np.testing.assert_array_equal(ds.time.values, ref.time.values)


def test_no_slack_check_by_default(slack_start):
    ds = es.simulate(small_config(), y0=slack_start)
    assert ds.attrs["status"] == "ok" and ds.sizes["time"] == N_SAVES and "warnings" not in ds.attrs


def test_constraint_residual_above_tolerance_stops_and_keeps_the_part_computed(start, tmp_path):
    ds = es.simulate(small_config(**{"solver.constraint_tolerance": 1e-30}), y0=start)
    assert ds.attrs["status"] == "constraint"
    msg = ds.attrs["message"]
    assert "constraint residual (constraint_residual)" in msg and "solver.constraint_tolerance = 1e-30" in msg
    level = re.search(r"the (position|velocity)-level", msg).group(1)
    (t_fail,) = _time_in(msg, "at t = ")
    res = ds.constraint_residual.sel(residual=level).values
    assert ds.time.values[-1] == pytest.approx(t_fail) and t_fail < DURATION
    assert res[-1] > 1e-30 and np.all(ds.constraint_residual.values[:-1] <= 1e-30)
    value = float(re.search(r"constraint_residual\) = ([-+0-9.eE]+)", msg).group(1))
    assert value == pytest.approx(res[-1], rel=1e-2)
    # the partial result is a complete file, as for the other failures (the CLI writes it and exits 1)
    es.write_dataset(ds, tmp_path / "partial.nc")
    back = xr.open_dataset(tmp_path / "partial.nc", engine="h5netcdf")
    assert back.attrs["status"] == "constraint" and back.sizes["time"] == ds.sizes["time"]


def test_flag_mode_continues_and_records_each_condition(slack_start):
    cfg = small_config(**{"solver.slack_time": 20.0, "solver.constraint_tolerance": 1e-30,
                          "solver.on_failure": "flag"})
    ds = es.simulate(cfg, y0=slack_start)
    assert ds.attrs["status"] == "ok" and ds.sizes["time"] == N_SAVES
    assert ds.time.values[-1] == DURATION and "flagged" in ds.attrs["message"]
    warnings = ds.attrs["warnings"].split("\n")
    slack = [w for w in warnings if w.startswith("slack: ")]
    assert len(slack) == 1 and f"main tether {SLACK_TETHER} went slack at" in slack[0].replace(
        re.search(r" \(tension_main_max[^)]*\)", slack[0]).group(0), "")
    constraint = [w for w in warnings if w.startswith("constraint: ")]
    assert 1 <= len(constraint) <= 2 and all(re.search(r"(position|velocity)-level", w) for w in constraint)
    assert all(_time_in(w, "t = ") for w in warnings)


@pytest.mark.parametrize("key, value, words", [
    ("solver.slack_time", 0.0, "> 0"),
    ("solver.slack_time", -5.0, "> 0"),
    ("solver.on_failure", "warn", "'flag'"),
    ("solver.on_failure", 1, "string"),
])
def test_bad_failure_keys_are_refused_naming_the_key(key, value, words):
    with pytest.raises(es.ConfigError) as err:
        small_config(**{key: value})
    assert key in str(err.value) and words in str(err.value)


def test_a_solve_that_makes_no_progress_fails_the_run(start, monkeypatch):
    """A segment's solve that returns where it began, status ok, would be called again forever:
    the run fails there instead, keeping what it saved."""
    from esail_jax._drivers import simulate as simulate_module

    real, calls = simulate_module._segment, []

    def stuck(model, y0):
        calls.append(1)
        if len(calls) > 3:
            raise RuntimeError("the solve was called again after it made no progress")
        return {**real(model, y0), "t_end": model.controls.start, "final": (y0.q, y0.qd)}

    monkeypatch.setattr(simulate_module, "_segment", stuck)
    ds = es.simulate(small_config(), y0=start)
    assert ds.attrs["status"] == "failed" and _time_in(ds.attrs["message"], "t = ") == [0.0]
    assert len(calls) == 1 and list(ds.time.values) == [0.0]
