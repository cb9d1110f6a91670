"""The host side of a running solve: stop requests (SIGINT/SIGTERM) and per-step reports.

A compiled diffrax solve holds the main thread until it returns, so a
Python signal handler cannot run during it. A watched solve
(:attr:`esail_jax.integrate.SolverOptions.watched`) calls :func:`on_step`
on the host every :data:`esail_jax.integrate.WATCH_EVERY` accepted steps;
that callback reports the step to :attr:`Watch.on_step` (a progress bar)
and reads the pipe that the C-level signal handler writes to at once
(``signal.set_wakeup_fd``), so a Ctrl-C ends the solve within a fraction
of a second. Runs (:mod:`esail_jax.simulate`), sweeps
(:mod:`esail_jax.sweep`) and tuning (:mod:`esail_jax.tune`) share it.
"""

import os
import signal
import threading
from collections.abc import Callable
from contextlib import contextmanager

import numpy as np

__all__ = ["Watch", "on_step", "signals_caught", "stop_requested"]


class Watch:
    """Process-wide state of the watched solves (class attributes).

    ``stop``: once set, every watched solve ends at its next report.
    ``signal``: the name of the signal that asked for the stop (``None``: none).
    ``wakeup_fd``: the read end of the ``signal.set_wakeup_fd`` pipe, while
    :func:`signals_caught` is active. ``on_start``: called once, from the
    first step (the solve is compiled and integrating). ``on_step``: called
    as ``on_step(t, dt, accepted)`` with each reported step attempt (start
    and size, s) and the accepted steps of the solve so far (a rejected
    attempt repeats the count).
    """

    stop = threading.Event()
    signal: str | None = None
    wakeup_fd: int | None = None
    on_start: Callable[[], None] | None = None
    on_step: Callable[[float, float, int], None] | None = None


def stop_requested() -> bool:
    """Whether a stop was asked for (reads the signal pipe; callable from the host at any time)."""
    if not Watch.stop.is_set() and Watch.wakeup_fd is not None:
        try:
            if os.read(Watch.wakeup_fd, 512):
                Watch.stop.set()
        except BlockingIOError:
            pass
    return Watch.stop.is_set()


def on_step(t0, t1, accepted):
    """Host side of a watched solve's report (the step ``[t0, t1]`` s, after ``accepted`` steps): whether to stop."""
    if Watch.on_start is not None:
        notify, Watch.on_start = Watch.on_start, None
        notify()
    if Watch.on_step is not None:
        Watch.on_step(float(t0), float(t1) - float(t0), int(accepted))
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
