"""Ctrl-C during ``esail sweep`` and ``esail tune``: a real subprocess is signalled mid-run.

The sweep keeps the members it finished and what the running block computed;
the tune writes the best iterate so far. Both exit 1 within seconds (the
running solve ends at its next step: a host callback per step reads the
signal pipe). ``esail run`` is tested the same way in test_checkpoint.py.
"""

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import esail_jax as es
from esail_jax._drivers.tune import read_history
from sails import TINY_GRADIENT, small_sail

pytestmark = pytest.mark.slow

# The bound on the time from the signal to the exit. The solve ends within a
# step (~1 ms); the rest is writing the result and interpreter shutdown,
# measured at ~10 s on a loaded 2-core box for `esail run`.
EXIT_BOUND = 30.0


class _Stderr:
    """Collects a subprocess's stderr on a thread (tqdm redraws with ``\\r``, not lines)."""

    def __init__(self, proc):
        self.text, self.proc = "", proc
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        while chunk := os.read(self.proc.stderr.fileno(), 4096):
            self.text += chunk.decode(errors="replace")

    def wait_for(self, fragment, timeout=900):
        deadline = time.time() + timeout
        while fragment not in self.text:
            assert self.proc.poll() is None, f"exited {self.proc.returncode} before {fragment!r}:\n{self.text}"
            assert time.time() < deadline, f"no {fragment!r} within {timeout} s:\n{self.text}"
            time.sleep(0.2)


def _interrupt(proc, err, sig=signal.SIGINT):
    """Signal ``proc``; return (seconds to exit, stdout, stderr)."""
    sent = time.time()
    proc.send_signal(sig)
    proc.wait(timeout=120)
    took = time.time() - sent
    err.thread.join(timeout=10)
    return took, proc.stdout.read(), err.text


def test_sweep_keeps_finished_members(tmp_path):
    """Four members in blocks of one; SIGINT once the first block is done: member 0 is ``ok`` over
    the whole span, member 1 ``interrupted`` part way with its saves so far, members 2-3 never
    started (``interrupted`` at t = 0, nothing saved); the file is written and the exit is 1."""
    # A member takes ~8 s here (compile aside), the first block ~25 s with the compile; the signal,
    # 1.5 s into member 1, lands well inside it and after several of its saves (every 5 s simulated).
    duration = 450.0
    cfg = small_sail(**{"output.duration": duration, "output.save_interval": 5.0})
    path, out = tmp_path / "c.toml", tmp_path / "sweep.nc"
    path.write_text(cfg.to_toml())
    proc = subprocess.Popen([sys.executable, "-m", "esail_jax.cli", "sweep", str(path), "--chunk-size", "1",
                             "--vary", "hub.spin_rate=0.004,0.0045,0.005,0.0055", "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = _Stderr(proc)
    err.wait_for("1/4")
    time.sleep(1.5)
    took, stdout, text = _interrupt(proc, err)
    assert took < EXIT_BOUND
    assert proc.returncode == 1, text
    assert "interrupted by SIGINT: 1 of 4 members finished" in text and "Traceback" not in text
    import xarray as xr

    with xr.open_dataset(out, engine="h5netcdf") as ds:
        status, t_end = list(ds.status.values), ds.t_end.values
        assert status == ["ok", "interrupted", "interrupted", "interrupted"], status
        assert t_end[0] == duration and 0.0 < t_end[1] < duration and np.all(t_end[2:] == 0.0)
        spin = ds.spin_rate.values
        assert np.all(np.isfinite(spin[0]))
        assert 1 < np.sum(np.isfinite(spin[1])) < spin.shape[1]  # the saves member 1 reached
        assert np.all(np.isnan(spin[2:]))
        assert ds.attrs["interrupted_by"] == "SIGINT"


def test_tune_writes_the_best_iterate_so_far(tmp_path):
    """A long Adam run on the tiny gradient sail, SIGINT after its second step: the tuned TOML holds
    the iterate of lowest loss among those evaluated, the history their losses, and the exit is 1."""
    cfg = es.default_config().replace(**{**TINY_GRADIENT, "control.gain_hub": 2.0, "control.gain_remote": 2.0,
                                          "output.duration": 3.0, "output.save_interval": 0.5})
    path, tuned = tmp_path / "c.toml", tmp_path / "tuned.toml"
    path.write_text(cfg.to_toml())
    proc = subprocess.Popen([sys.executable, "-m", "esail_jax.cli", "tune", str(path), "--objective", "spin_rate",
                             "--params", "control.gain_hub", "--steps", "100000", "--learning-rate", "0.01",
                             "-o", str(tuned)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = _Stderr(proc)
    err.wait_for("step    2")
    took, stdout, text = _interrupt(proc, err)
    assert took < EXIT_BOUND
    assert proc.returncode == 1, text
    assert "interrupted by SIGINT" in text and "best iterate" in text and "Traceback" not in text
    history = read_history(tuned.with_suffix(".history.csv"))
    assert 2 <= len(history["loss"]) < 100000 and np.all(np.isfinite(history["loss"]))
    best = int(np.argmin(history["loss"]))
    written = es.load_config(tuned)
    assert written["control.gain_hub"] == pytest.approx(history["control.gain_hub"][best], rel=1e-12)
    assert "interrupted by SIGINT" in tuned.read_text().splitlines()[0]
