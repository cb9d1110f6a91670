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
from esail_jax.results import load_checkpoint
from esail_jax.simulate import resume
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


def test_sigterm_writes_partial_result_and_checkpoint(tmp_path):
    """SIGTERM during ``esail run``: partial NetCDF and a checkpoint written, exit status 1."""
    cfg = _config(**{"output.duration": 4000.0, "output.save_interval": 100.0,
                     "output.checkpoint_interval": 100.0})
    path = tmp_path / "cfg.toml"
    path.write_text(cfg.to_toml())
    out = tmp_path / "run.nc"
    ckpt = tmp_path / "run.nc.ckpt"
    proc = subprocess.Popen([sys.executable, "-m", "esail_jax.cli", "run", str(path), "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 600
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert ckpt.exists(), proc.communicate()[1] if proc.poll() is not None else "no checkpoint in time"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err
    assert "interrupted by SIGTERM" in err and "esail resume" in err
    assert "Traceback" not in err
    part = load_checkpoint(ckpt)
    t_stop = part.attrs["checkpoint_time"]
    assert 100.0 <= t_stop < 4000.0
    import xarray as xr

    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert ds.attrs["status"] == "interrupted"
        assert float(ds.time[-1]) == t_stop
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".esail-")]  # no half-written temporaries
