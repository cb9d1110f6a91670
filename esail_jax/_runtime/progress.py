"""A run's progress bar: simulated time, the mean step, steps taken, time left.

Fed by :func:`esail_jax._drivers.simulate.simulate` after each segment of the run
(at most :data:`esail_jax._solvers.integrate.SEGMENT_STEPS` steps) with the time reached and the
step counts so far; it redraws at most every ``refresh`` seconds of wall time.
"""

import time

__all__ = ["StepBar", "count_bar"]


class StepBar:
    """A tqdm bar over the simulated span ``[t0, t1]`` (s), drawn from the first report (after compile)."""

    def __init__(self, t0: float, t1: float, *, steps: int = 0, rejected: int = 0, refresh: float = 0.25):
        """``steps``, ``rejected``: the counts at ``t0`` (a resumed run's earlier steps)."""
        self.t0, self.t1, self.refresh = float(t0), float(t1), float(refresh)
        self.bar = None
        self.t, self.steps, self.rejected, self.dt = self.t0, int(steps), int(rejected), 0.0
        self.next_draw = 0.0

    def update(self, t: float, steps: int, rejected: int) -> None:
        """A report: the run reached ``t`` (s) after ``steps`` accepted and ``rejected`` rejected steps in all.

        The bar's step is the mean accepted step since the last report.
        """
        if steps > self.steps:
            self.dt = (t - self.t) / (steps - self.steps)
        self.t, self.steps, self.rejected = float(t), int(steps), int(rejected)
        now = time.monotonic()
        if now >= self.next_draw:
            self.next_draw = now + self.refresh
            self._draw()

    def _draw(self) -> None:
        attempts = self.steps + self.rejected
        text = (f"t = {self.t:.6g} / {self.t1:.6g} s, dt = {self.dt:.3g} s, {self.steps} steps "
                f"({self.rejected / max(attempts, 1):.0%} rejected)")
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.t1 - self.t0, desc=text,
                            bar_format="esail run: {percentage:3.0f}%|{bar}| {desc} [{elapsed}<{remaining}]")
        self.bar.n = min(max(self.t - self.t0, 0.0), self.t1 - self.t0)
        self.bar.set_description_str(text, refresh=True)

    def close(self) -> None:
        """Draw the last report and release the line (nothing if nothing was reported)."""
        if self.bar is None:
            return
        self._draw()
        self.bar.close()


def count_bar(total, progress, unit):
    """A tqdm bar over ``total`` items named ``unit`` (a sweep's blocks or tasks), or None without ``progress``."""
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, unit=unit, desc="sweep")
