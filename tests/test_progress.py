"""The run's progress bar (esail_jax._runtime.progress), fed the step counts after each segment of a run."""

import io

from esail_jax._runtime.progress import StepBar


def _bar(monkeypatch, **kw):
    stream = io.StringIO()
    import tqdm.auto

    real = tqdm.auto.tqdm
    monkeypatch.setattr(tqdm.auto, "tqdm", lambda *a, **k: real(*a, file=stream, **k))
    return StepBar(0.0, 100.0, **kw), stream


def test_reports_mean_step_steps_and_rejections(monkeypatch):
    """The bar shows the mean accepted step of the last segment and the rejected share of all attempts."""
    bar, stream = _bar(monkeypatch, refresh=0.0)
    for t, steps, rejected in ((10.0, 50, 10), (20.0, 90, 30)):
        bar.update(t, steps, rejected)
    assert (bar.steps, bar.rejected, bar.t) == (90, 30, 20.0)
    assert abs(bar.dt - 10.0 / 40) < 1e-15
    bar.close()
    text = stream.getvalue()
    assert "t = 20 / 100 s, dt = 0.25 s, 90 steps (25% rejected)" in text and " 20%|" in text


def test_a_resumed_run_counts_from_its_earlier_steps(monkeypatch):
    """A bar started with a resumed run's counts takes its first mean step from them, not from zero."""
    stream = io.StringIO()
    import tqdm.auto

    real = tqdm.auto.tqdm
    monkeypatch.setattr(tqdm.auto, "tqdm", lambda *a, **k: real(*a, file=stream, **k))
    bar = StepBar(50.0, 100.0, steps=1000, rejected=0, refresh=0.0)
    bar.update(60.0, 1020, 0)
    assert bar.dt == 0.5
    bar.close()
    assert "t = 60 / 100 s, dt = 0.5 s, 1020 steps (0% rejected)" in stream.getvalue()


def test_draws_at_most_once_per_refresh(monkeypatch):
    """Reports inside one refresh interval draw once."""
    bar, _ = _bar(monkeypatch, refresh=3600.0)
    draws = []
    monkeypatch.setattr(bar, "_draw", lambda: draws.append(bar.t))
    for k in range(1, 501):
        bar.update(0.1 * k, 10 * k, 0)
    assert draws == [0.1]


def test_nothing_reported_draws_nothing(monkeypatch):
    """A run that failed before its first segment leaves no bar behind."""
    bar, stream = _bar(monkeypatch)
    bar.close()
    assert bar.bar is None and stream.getvalue() == ""
