"""A run's progress bar: simulated time, the current step size, steps taken, time left.

Fed by the reports of a watched solve (:mod:`esail_jax.watch`): every
:data:`esail_jax.integrate.WATCH_EVERY` accepted steps the solve reports the
step it attempts and its count of accepted steps; the bar redraws at most
every ``refresh`` seconds of wall time.
"""

import time

__all__ = ["StepBar"]


class StepBar:
    """A tqdm bar over the simulated span ``[t0, t1]`` (s), started at the first report (after compile)."""

    def __init__(self, t0: float, t1: float, *, refresh: float = 0.25):
        self.t0, self.t1, self.refresh = float(t0), float(t1), float(refresh)
        self.bar = None
        self.t, self.dt = self.t0, 0.0
        self.accepted = 0  # accepted steps of the earlier solves (chunks, deployment segments)
        self.last = None  # accepted steps of the current solve at its last report
        self.reports = self.repeats = 0
        self.next_draw = 0.0

    def step(self, t: float, dt: float, accepted: int) -> None:
        """A report: the attempted step starts at ``t`` (s) with size ``dt`` (s), after ``accepted`` steps.

        A report that repeats the count is a rejected attempt; a count lower
        than the last is a new solve (the next chunk or segment).
        """
        if self.last is not None and accepted < self.last:
            self.accepted += self.last
        if accepted == self.last:
            self.repeats += 1
        self.reports += 1
        self.t, self.dt, self.last = t, dt, accepted
        now = time.monotonic()
        if now >= self.next_draw:
            self.next_draw = now + self.refresh
            self._draw()

    @property
    def steps(self) -> int:
        """Accepted steps so far (at the last report)."""
        return self.accepted + (self.last or 0)

    def _draw(self) -> None:
        text = (f"t = {self.t:.6g} / {self.t1:.6g} s, dt = {self.dt:.3g} s, {self.steps} steps "
                f"(~{self.repeats / max(self.reports, 1):.0%} rejected)")
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.t1 - self.t0, desc=text,
                            bar_format="esail run: {percentage:3.0f}%|{bar}| {desc} [{elapsed}<{remaining}]")
        self.bar.n = min(max(self.t - self.t0, 0.0), self.t1 - self.t0)
        self.bar.set_description_str(text, refresh=True)

    def close(self, t: float | None = None, steps: int | None = None) -> None:
        """Draw the final state (where the run ended: ``t`` s after ``steps`` accepted steps) and release the line."""
        if self.bar is None and self.last is None:
            return
        if t is not None:
            self.t = float(t)
        if steps is not None:
            self.accepted, self.last = int(steps), 0
        self._draw()
        self.bar.close()
