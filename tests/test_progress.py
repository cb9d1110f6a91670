"""The run's progress bar (esail_jax.progress), fed the sampled step reports of a watched solve."""

import io

from esail_jax.progress import StepBar


def _bar(monkeypatch, **kw):
    stream = io.StringIO()
    import tqdm.auto

    real = tqdm.auto.tqdm
    monkeypatch.setattr(tqdm.auto, "tqdm", lambda *a, **k: real(*a, file=stream, **k))
    return StepBar(0.0, 100.0, **kw), stream


def test_reports_step_size_steps_and_rejections(monkeypatch):
    """A report repeating the accepted count is a rejected attempt; the bar shows the last step size."""
    bar, stream = _bar(monkeypatch, refresh=0.0)
    for t, dt, n in ((0.0, 0.5, 0), (10.0, 0.4, 128), (10.0, 0.2, 128), (20.0, 0.3, 256)):
        bar.step(t, dt, n)
    assert (bar.steps, bar.repeats, bar.reports, bar.dt, bar.t) == (256, 1, 4, 0.3, 20.0)
    bar.close()
    text = stream.getvalue()
    assert "t = 20 / 100 s, dt = 0.3 s, 256 steps (~25% rejected)" in text and " 20%|" in text


def test_counts_add_up_across_solves(monkeypatch):
    """Chunks and deployment segments are separate solves whose counts restart at 0: the bar adds them,
    and its final draw shows where the run ended."""
    bar, stream = _bar(monkeypatch, refresh=0.0)
    for t, dt, n in ((0.0, 1.0, 0), (40.0, 1.0, 128), (50.0, 1.0, 0), (90.0, 1.0, 128)):
        bar.step(t, dt, n)
    assert bar.steps == 256
    bar.close(100.0, 300)
    assert "t = 100 / 100 s, dt = 1 s, 300 steps" in stream.getvalue()


def test_draws_at_most_once_per_refresh(monkeypatch):
    """Reports inside one refresh interval draw once."""
    bar, _ = _bar(monkeypatch, refresh=3600.0)
    draws = []
    monkeypatch.setattr(bar, "_draw", lambda: draws.append(bar.t))
    for k in range(1, 501):
        bar.step(0.01 * k, 0.01, 128 * k)
    assert draws == [0.01]
