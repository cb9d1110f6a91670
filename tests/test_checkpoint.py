"""Checkpoint, resume and interruption.

The in-process runs use the structure and save count of tests/test_dynamics.py
(4 tethers x 4 elements of 1 km, 41 saved times), so within one pytest
process they share its compiled solve.
"""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import esail_jax as es
from esail_jax._io.results import load_checkpoint
from esail_jax._drivers.simulate import resume
from sails import small_sail

N_SAVES = 41


def _config(**extra):
    return small_sail(**{"output.duration": 40.0, "output.save_interval": 1.0,
                         "output.checkpoint_interval": 10.0, **extra})


@pytest.fixture(scope="module")
def uninterrupted():
    return es.simulate(_config())


def test_resume_reproduces_the_uninterrupted_run_bitwise(uninterrupted, tmp_path):
    """Stop at a checkpoint, resume from the file: every saved value is bitwise the same.

    Both runs integrate the same chunks (output.checkpoint_interval) with the
    same compiled solve from the same states, so nothing can differ.
    """
    ckpt = tmp_path / "run.nc.ckpt"
    part = es.simulate(_config(), checkpoint=str(ckpt), stop_at=20.0)
    assert part.attrs["status"] == "interrupted"
    assert part.time.values[-1] == 20.0 and ckpt.exists()
    saved = load_checkpoint(ckpt)
    assert saved.attrs["checkpoint_time"] == 20.0
    assert saved["state_q"].shape == (3, 4 + 4 * 4 + 4 * 1)

    full = resume(ckpt, checkpoint=str(ckpt))
    assert full.attrs["status"] == "ok"
    assert not ckpt.exists()  # a completed run removes its checkpoint
    np.testing.assert_array_equal(full.time.values, uninterrupted.time.values)
    for name in uninterrupted.data_vars:
        np.testing.assert_array_equal(full[name].values, uninterrupted[name].values, err_msg=name)
    assert full.attrs["num_steps"] == uninterrupted.attrs["num_steps"]


def test_chunked_run_matches_a_single_solve(uninterrupted):
    """Chunking restarts the step-size controller only: the result agrees to the tolerance.

    rtol = atol = 1e-7 over 40 s: positions (~1 km) agree to 1e-6 relative.
    """
    single = es.simulate(_config(**{"output.checkpoint_interval": None}))
    scale = np.abs(single.sun_distance_increment.values).max()
    diff = np.abs(single.sun_distance_increment.values - uninterrupted.sun_distance_increment.values).max()
    assert diff < 1e-6 * scale + 1e-6


def test_save_windows_keep_every_saved_time_once(uninterrupted, monkeypatch):
    """A run with more saved times than a segment is handed (``integrate.SAVE_WINDOW``) saves each once.

    81 times at 0.5 s in one chunk with a window of 41 (the compiled shape of
    this module's runs): the first segment ends at the 41st time (20 s), the
    second gets the other 40 and a pad, which is dropped. The step-size
    controller restarts at 20 s only, so the integer times agree with the
    chunked run to the tolerance, as in the test above.
    """
    monkeypatch.setattr("esail_jax._drivers.simulate.SAVE_WINDOW", N_SAVES)
    fine = es.simulate(_config(**{"output.save_interval": 0.5, "output.checkpoint_interval": None}))
    assert fine.attrs["status"] == "ok"
    np.testing.assert_array_equal(fine.time.values, 0.5 * np.arange(81))
    coarse = fine.sun_distance_increment.values[::2]
    scale = np.abs(coarse).max()
    assert np.abs(coarse - uninterrupted.sun_distance_increment.values).max() < 1e-6 * scale + 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_a_run_within_seconds(sig, tmp_path):
    """SIGINT or SIGTERM during ``esail run`` of a long case with no checkpoint_interval (one chunk):
    the run ends at the end of its running segment (at most 1 000 steps of ~0.3 ms here), and the
    process writes the partial NetCDF (every save computed so far) and a checkpoint at the stop time
    and exits 1 with no traceback. Measured on a loaded 2-core box when the solve checked every 128
    steps: 11.2-11.3 s from the signal to the exit, nearly all of it the two NetCDF writes and
    interpreter shutdown; 30 s bounds it without depending on the machine's load."""
    cfg = _config(**{"output.duration": 40000.0, "output.save_interval": 10.0, "output.checkpoint_interval": None,
                     "output.progress": True})
    path = tmp_path / "cfg.toml"
    path.write_text(cfg.to_toml())
    out, ckpt = tmp_path / "run.nc", tmp_path / "run.nc.ckpt"
    proc = subprocess.Popen([sys.executable, "-m", "esail_jax.cli", "run", str(path), "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    deadline = time.time() + 600
    while time.time() < deadline:  # the message of the first step: compiled, integrating
        line = proc.stderr.readline()
        seen.append(line)
        if not line or "integrating" in line:
            break
    assert "integrating" in seen[-1], "".join(seen)
    time.sleep(4.0)  # ~4000 steps of ~1 ms: a few hundred simulated seconds
    sent = time.time()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert time.time() - sent < 30.0
    assert proc.returncode == 1, err
    assert f"interrupted by {sig.name}" in err and "esail resume" in err and "Traceback" not in err
    assert "esail run:" in err and "dt = " in err and "rejected)" in err  # the progress bar drew
    part = load_checkpoint(ckpt)
    t_stop = part.attrs["checkpoint_time"]
    import xarray as xr

    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert ds.attrs["status"] == "interrupted" and ds.sizes["time"] > 1
        assert float(ds.time[-1]) <= t_stop < float(ds.time[-1]) + 10.0 < 40000.0
        np.testing.assert_array_equal(ds.time.values, part.time.values)
    assert not [f for f in os.listdir(tmp_path) if ".tmp" in f]  # no half-written temporaries
