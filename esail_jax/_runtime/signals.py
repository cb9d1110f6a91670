"""Stop requests (SIGINT/SIGTERM) for running solves and the host code between them.

A compiled diffrax solve holds the main thread until it returns, so a
Python signal handler cannot run during it. :func:`signals_caught` turns a
signal into a stop request: a single run (:mod:`esail_jax._drivers.simulate`) checks
it between its segments; the solves of sweeps (:mod:`esail_jax._drivers.sweep`) and
tuning (:mod:`esail_jax._drivers.tune`), which are not split, are interruptible
(:attr:`esail_jax._solvers.integrate.SolverOptions.interruptible`) and call
:func:`on_step` on the host every :data:`esail_jax._solvers.integrate.WATCH_EVERY`
accepted steps; it reads the pipe that the C-level signal handler writes to
at once (``signal.set_wakeup_fd``), so a Ctrl-C ends the solve within a
fraction of a second.
"""

import os
import signal
import threading
from contextlib import contextmanager

import numpy as np

__all__ = ["Watch", "on_step", "signals_caught", "stop_requested"]


class Watch:
    """Process-wide state of the stop requests (class attributes).

    ``stop``: once set, every interruptible solve ends at its next report.
    ``signal``: the name of the signal that asked for the stop (``None``: none).
    ``wakeup_fd``: the read end of the ``signal.set_wakeup_fd`` pipe, while
    :func:`signals_caught` is active.
    """

    stop = threading.Event()
    signal: str | None = None
    wakeup_fd: int | None = None


def stop_requested() -> bool:
    """Whether a stop was asked for (reads the signal pipe; callable from the host at any time)."""
    if not Watch.stop.is_set() and Watch.wakeup_fd is not None:
        try:
            if os.read(Watch.wakeup_fd, 512):
                Watch.stop.set()
        except BlockingIOError:
            pass
    return Watch.stop.is_set()


def on_step(accepted):
    """Host side of an interruptible solve's report (after ``accepted`` steps): whether to stop."""
    return np.bool_(stop_requested())


def _handler(signum, frame):
    Watch.signal = signal.Signals(signum).name
    Watch.stop.set()


@contextmanager
def signals_caught(enabled: bool = True):
    """While the block runs (if ``enabled``): SIGINT/SIGTERM ask for a stop instead of raising.

    A running watched solve ends at its next report; host code between solves
    checks :func:`stop_requested`. ``Watch.signal`` names the signal once
    the Python handler has run (after the solve returns); both are reset
    when the block ends.
    """
    if not enabled:
        yield
        return
    Watch.signal = None
    Watch.stop.clear()
    read, write = os.pipe()
    os.set_blocking(read, False)
    os.set_blocking(write, False)
    previous = {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    old_fd = signal.set_wakeup_fd(write)
    Watch.wakeup_fd = read
    try:
        yield
    finally:
        signal.set_wakeup_fd(old_fd)
        Watch.wakeup_fd, Watch.signal = None, None
        Watch.stop.clear()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        os.close(read)
        os.close(write)
