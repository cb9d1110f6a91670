"""Tuning with optax: a few Adam steps on a tiny problem decrease the
loss, the tuned TOML round-trips, the loss history is written, bad input
exits 2 before any compilation.

One tiny structure (3 tethers x 2 elements, 1 km, hub + remote control with
smooth saturation active, smooth tension), fixed 0.05 s Tsit5 steps over
3 s; the API and the CLI runs use the same optimizer and objective objects,
so they share one compiled step.
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax import cli
from esail_jax.config import ConfigError, load_config
from esail_jax._drivers.tune import OBJECTIVES, read_history, tune
from sails import TINY_GRADIENT

TINY = {**TINY_GRADIENT, "control.gain_hub": 2.0, "control.gain_remote": 2.0,
        "output.duration": 3.0, "output.save_interval": 0.5}
KEYS = ["control.gain_hub", "control.gain_remote"]
STEPS, LR = 3, 0.2


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    cfg = es.default_config().replace(**TINY)
    path = folder / "tiny.toml"
    path.write_text(cfg.to_toml())
    return cfg, path, folder


@pytest.fixture(scope="module")
def result(tiny):
    cfg, _, _ = tiny
    return tune(cfg, KEYS, objective="spin_rate", optimizer="adam", steps=STEPS, learning_rate=LR)


@pytest.mark.slow
def test_adam_steps_decrease_the_loss(result):
    h = result.history
    assert len(h) == STEPS + 1 and np.all(np.isfinite(h))
    assert h[-1] < h[0] * (1 - 1e-4), h
    assert np.all(np.diff(h) < 0), h  # small steps on a smooth problem: monotone
    # over a 3 s window the spin-up gained is tiny and the effort penalty dominates: gains fall
    assert all(result.params[key] != TINY[key] for key in KEYS)
    assert result.best_params == result.params  # monotone: the last iterate is the best


@pytest.mark.slow
def test_tuned_toml_round_trips(result, tiny):
    _, _, folder = tiny
    toml, hist = result.write(folder / "tuned.toml")
    back = load_config(toml)
    assert back == result.config
    for key in KEYS:
        assert back[key] == result.params[key]
    assert back["main_tether.length"] == TINY["main_tether.length"]
    table = read_history(hist)
    assert list(table) == ["step", "loss", "slack_crossings", "first_slack_crossing", *KEYS]
    np.testing.assert_array_equal(table["loss"], result.history)
    np.testing.assert_array_equal(table["slack_crossings"], result.slack_crossings)  # one per iterate
    np.testing.assert_array_equal(table["first_slack_crossing"], result.first_slack_crossing)
    np.testing.assert_array_equal(table[KEYS[0]], result.values[:, 0])


@pytest.mark.slow
def test_cli_tune_writes_the_same_result(result, tiny, capsys):
    _, path, folder = tiny
    out = folder / "cli_tuned.toml"
    code = cli.main(["tune", str(path), "--objective", "spin_rate", "--params", ",".join(KEYS),
                     "--steps", str(STEPS), "--learning-rate", str(LR), "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    tuned = load_config(out)
    for key in KEYS:
        assert math.isclose(tuned[key], result.params[key], rel_tol=1e-12)
    assert (folder / "cli_tuned.history.csv").exists()
    assert "->" in captured.out


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--objective", "spin", "--params", "control.gain_hub"], "spin_rate"),
        (["--objective", "spin_rate", "--params", "control.gian_hub"], "control.gain_hub"),
        (["--objective", "spin_rate", "--params", "main_tether.elements"], "not a tunable"),
        (["--objective", "spin_rate", "--params", "control.gain_hub", "--steps", "0"], "--steps"),
        (["--objective", "spin_rate", "--params", "control.gain_hub", "--learning-rate", "-1"], "learning"),
        (["--params", "control.gain_hub"], "--objective"),
        (["--objective", "spin_rate", "--params", "control.gain_hub", "--optimizer", "newton"], "invalid choice"),
        (["--objective", "nutation", "--params", "control.gain_hub", "--effort-weight", "0.1"], "--effort-weight"),
    ],
)
def test_cli_bad_input_exits_2(tiny, tmp_path, extra, words, capsys):
    _, path, _ = tiny
    code = cli.main(["tune", str(path), *extra, "-o", str(tmp_path / "t.toml")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert words in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "t.toml").exists()


def test_cli_missing_output_dir_exits_2(tiny, tmp_path, capsys):
    _, path, _ = tiny
    code = cli.main(["tune", str(path), "--objective", "nutation", "--params", "attitude.spin_plane_offset",
                     "-o", str(tmp_path / "nowhere" / "t.toml")])
    assert code == 2
    assert "does not exist" in capsys.readouterr().err


def test_api_bad_input(tiny):
    cfg, _, _ = tiny
    with pytest.raises(ConfigError, match="objective"):
        tune(cfg, KEYS, objective="speed")
    with pytest.raises(ConfigError, match="optimizer"):
        tune(cfg, KEYS, optimizer="adamw")
    with pytest.raises(ConfigError, match="twice"):
        tune(cfg, ["control.gain_hub", "control.gain_hub"])
    with pytest.raises(ConfigError, match="steps"):
        tune(cfg, KEYS, steps=0)
    assert set(OBJECTIVES) >= {"spin_rate", "nutation"}


def test_bounded_keys_stay_inside_their_range():
    # voltage_control.margin is in [0, 0.5]: a logistic through its start, never past a bound;
    # an unbounded positive gain stays log-parametrised (a relative step)
    from esail_jax._drivers.tune import _Problem, _scales

    cfg = es.default_config()
    keys = ("voltage_control.margin", "control.gain_hub")
    base = {"voltage_control.margin": jnp.asarray(0.2), "control.gain_hub": jnp.asarray(10.0)}
    scales = _scales(cfg, keys, base)
    assert [s[0] for s in scales] == ["bounded", "log"]
    problem = _Problem(f=None, base=base, scales=scales, objective=None)
    at = lambda x: {k: float(v) for k, v in problem.values({keys[0]: jnp.asarray(x), keys[1]: jnp.asarray(x)}).items()}  # noqa: E731
    assert at(0.0) == pytest.approx({keys[0]: 0.2, keys[1]: 10.0}, rel=1e-15)
    assert 0.49 < at(8.0)[keys[0]] < 0.5 and 0.0 < at(-8.0)[keys[0]] < 0.01
    assert at(1.0)[keys[1]] == pytest.approx(10.0 * np.e, rel=1e-15)
