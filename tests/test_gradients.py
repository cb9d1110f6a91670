"""Gradients through the coupled model: reverse and forward mode against
central finite differences, vmap/grad commutation, one compile for all values,
no NaN in a slack-prone case, the config-key chain rule, the sensitivity CLI.

One tiny structure (3 tethers x 2 elements, aux ring of 2-element tethers,
1 km, hub + remote control, smooth tension and smooth saturation), a fixed
Tsit5 step of 0.05 s over 2 s: the discrete map is smooth, so central
differences of the discrete solution approximate its AD derivative to
O(h^2) + round-off / h. Compiled functions are built once per module.

Tolerance (stated): per parameter p_k, with every observable scaled by its
value, ``|J_ad[:, k] - J_fd[:, k]| <= 1e-5 |J_fd[:, k]| + 1e-6`` where
columns are ``d (obs / obs0) / d ln p`` (relative FD step 1e-4; the 1e-6
floor is the FD round-off of the root tension, a small difference of
squared lengths). Forward and reverse mode agree to 1e-8.

Compiles (4): the forward-mode Jacobian (``sensitivity``, shared with the
CLI test), a batched reverse Jacobian with its primal (FD points included),
``grad(vmap)``, and the hard-tension case.
"""

import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax import cli
from esail_jax.config import ConfigError
from esail_jax._drivers.gradients import observables_fn, parse_observable, sensitivity
from sails import TINY_GRADIENT, tiny_gradient_sail

TINY = {**TINY_GRADIENT, "attitude.configuration": "III", "control.gain_hub": 10.0, "control.gain_remote": 10.0,
        "output.duration": 2.0, "output.save_interval": 1.0}

WRT = (
    "control.gain_hub", "control.gain_remote", "control.desired_spin_rate", "attitude.spin_plane_offset",
    "attitude.sail_angle_deg", "main_tether.length", "main_tether.youngs_modulus",
    "aux_tether.youngs_modulus", "main_tether.linear_density", "aux_tether.linear_density",
    "remote_unit.mass", "main_tether.voltage", "environment.thrust_coefficient", "hub.spin_rate",
)

# observables read at the last saved time (t = 2 s); all well above their round-off
READ = (
    ("hub_omega_b", 0), ("spin_rate", None), ("tension_main", 0), ("tension_aux", 0), ("thrust_b", 0),
    ("thrust_b", 1), ("control_torque", None), ("control_force", 0), ("r_cm_b", 0),
)
OF = tuple(n if i is None else f"{n}.{'xyz'[i] if n in ('hub_omega_b', 'thrust_b', 'r_cm_b') else i}" for n, i in READ)
H_REL = 1e-4
RTOL, ATOL = 1e-5, 1e-6


def tiny_config(**changes):
    return tiny_gradient_sail(**{**TINY, **changes})


def readout(f, values):
    obs = f(values)
    return jnp.stack([obs[n][-1] if i is None else obs[n][-1, i] for n, i in READ])


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=1)
def reverse_batch(f, batch):
    """vmap(jacrev(readout)) with the primal: reverse Jacobians and FD points in one compile."""
    # lax.map, not vmap: a vmapped reverse-mode solve wedged XLA:CPU's thread pool (all workers idle)
    return jax.lax.map(jax.jacrev(lambda v: (readout(f, v), readout(f, v)), has_aux=True), batch)


@pytest.fixture(scope="module")
def setup():
    cfg = tiny_config()
    f_rev = observables_fn(cfg, wrt=WRT, adjoint="checkpoint")
    v0 = f_rev.values0
    p0 = np.array([float(v0[k]) for k in WRT])
    n = len(WRT)
    # forward mode through the library (the CLI test below reuses this compile)
    sens = sensitivity(cfg, of=OF, at=[2.0], wrt=WRT, mode="forward")
    j_fwd = sens.jacobian[:, 0, :]
    # reverse mode at v0 and v1 = 1.01 v0, and the central-difference points
    h = H_REL * np.abs(p0)
    pts = np.concatenate([p0[None], 1.01 * p0[None], p0 + np.diag(h), p0 - np.diag(h)])
    as_dict = lambda a: {k: jnp.asarray(a[:, i]) for i, k in enumerate(WRT)}  # noqa: E731
    jac, prim = reverse_batch(f_rev, as_dict(pts))
    jac = np.stack([np.asarray(jac[k]) for k in WRT], axis=-1)  # (points, outputs, params)
    prim = np.asarray(prim)
    j_fd = (prim[2:2 + n] - prim[2 + n:]).T / (2.0 * h)
    return dict(cfg=cfg, f_rev=f_rev, v0=v0, p0=p0, base=prim[0], j_fwd=j_fwd, j_fd=j_fd, j_rev=jac[0],
                j_rev_b=jac[:2], batch=as_dict(pts[:2]), pts=pts, as_dict=as_dict, sens=sens)


def _scaled(setup, jac):
    """Columns d(obs/obs0)/d ln p."""
    return jac * setup["p0"][None, :] / np.abs(setup["base"])[:, None]


def _check_column(setup, jac, k):
    ad, fd = _scaled(setup, jac)[:, k], _scaled(setup, setup["j_fd"])[:, k]
    err = np.linalg.norm(ad - fd)
    assert np.all(np.isfinite(ad))
    assert np.linalg.norm(fd) > 1e-4, f"{WRT[k]}: the readout hardly depends on it (test would be void)"
    assert err <= RTOL * np.linalg.norm(fd) + ATOL, (
        f"{WRT[k]}: |AD - FD| = {err:.3e}, |FD| = {np.linalg.norm(fd):.3e}\nAD {ad}\nFD {fd}"
    )


@pytest.mark.parametrize("k", range(len(WRT)), ids=WRT)
@pytest.mark.slow
def test_reverse_matches_finite_differences(setup, k):
    _check_column(setup, setup["j_rev"], k)


@pytest.mark.parametrize("k", range(len(WRT)), ids=WRT)
@pytest.mark.slow
def test_forward_matches_finite_differences(setup, k):
    _check_column(setup, setup["j_fwd"], k)


@pytest.mark.slow
def test_forward_equals_reverse(setup):
    a, b = _scaled(setup, setup["j_fwd"]), _scaled(setup, setup["j_rev"])
    np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10 * np.abs(b).max())


@pytest.mark.slow
def test_vmap_grad_equals_grad_vmap(setup):
    """grad(sum_i s(v_i)) over a batch == vmap(grad s), s = w . readout (w: 1/|obs0|)."""
    f, batch = setup["f_rev"], setup["batch"]
    w = jnp.asarray(1.0 / np.abs(setup["base"]))
    total = lambda b: jnp.sum(jax.vmap(lambda v: w @ readout(f, v))(b))  # noqa: E731
    g = eqx.filter_jit(jax.grad(total))(batch)
    g = np.stack([np.asarray(g[k]) for k in WRT], axis=-1)  # (2, params)
    vmap_grad = np.einsum("o,bop->bp", np.asarray(w), setup["j_rev_b"])
    np.testing.assert_allclose(g, vmap_grad, rtol=1e-10, atol=1e-13 * np.abs(vmap_grad).max())
    assert not np.allclose(g[0], g[1])  # the two parameter sets really differ


@pytest.mark.slow
def test_one_compile_serves_all_values(setup):
    """New values, and a config differing only in continuous values, reuse the compile."""
    other = observables_fn(
        tiny_config(**{"main_tether.length": 800.0, "control.gain_hub": 3.0, "hub.spin_rate": 0.005}),
        wrt=WRT, adjoint="checkpoint",
    )
    pts = setup["pts"] * 1.02  # same shapes, new values
    jac, prim = reverse_batch(other, setup["as_dict"](pts))  # assert_max_traces raises if retraced
    assert np.all(np.isfinite(np.asarray(prim)))
    assert not np.allclose(np.asarray(prim)[0], setup["base"])


@pytest.mark.slow
def test_config_key_chain_rule(setup):
    """Degrees -> radians, and the aux chord follows the main-tether length."""
    f, v0 = setup["f_rev"], setup["v0"]
    p = f.params_for({**v0, "attitude.sail_angle_deg": jnp.asarray(45.0)})
    assert math.isclose(float(p.sail_angle), math.pi / 4, rel_tol=1e-15)
    d_angle = jax.grad(lambda v: f.params_for(v).sail_angle)(v0)["attitude.sail_angle_deg"]
    assert math.isclose(float(d_angle), math.pi / 180, rel_tol=1e-15)
    d_chord = jax.grad(lambda v: f.params_for(v).aux_length)(v0)["main_tether.length"]
    assert math.isclose(float(d_chord), 2 * math.sin(math.pi / 3), rel_tol=1e-14)
    assert math.isclose(float(f.params.aux_length), es.config.aux_length(setup["cfg"]), rel_tol=1e-14)
    # configuration III: offset = +H/2 follows the hub height when the offset is not set
    g = observables_fn(setup["cfg"], wrt=["hub.height"])
    d_off = jax.grad(lambda v: g.params_for(v).spin_plane_offset)(g.values0)["hub.height"]
    assert float(d_off) == 0.5
    # the sensitivity object: units per degree, normalised, flat dict for one row
    sens = setup["sens"]
    k = WRT.index("attitude.sail_angle_deg")
    assert sens.params[k] == 30.0
    norm = sens.normalized()
    assert math.isclose(norm[1, 0, k], sens.jacobian[1, 0, k] * 30.0 / sens.value[1, 0], rel_tol=1e-14)
    one = type(sens)(of=("spin_rate",), at=(2.0,), wrt=WRT, jacobian=sens.jacobian[1:2], value=sens.value[1:2],
                     params=sens.params)
    assert list(one.to_dict()) == list(WRT)


@pytest.mark.slow
def test_slack_prone_gradient_has_no_nan():
    """Hard tension, unstretched start: elements go slack, the gradient stays finite."""
    cfg = tiny_config(**{"solver.tension_model": "hard", "control.saturation": "clip"})
    keys = ("main_tether.youngs_modulus", "remote_unit.mass", "control.gain_remote", "hub.spin_rate")
    f = observables_fn(cfg, wrt=keys)

    def loss(v):
        obs = f(v)
        return obs["tension_main"][-1, 0] + 1e3 * obs["hub_omega_b"][-1, 1], jnp.max(obs["slack_elements"])

    (value, slack), grad = eqx.filter_jit(jax.value_and_grad(loss, has_aux=True))(f.values0)
    assert float(slack) > 0, "the case must have slack elements"
    assert np.isfinite(float(value))
    for k in keys:
        assert np.isfinite(float(grad[k])), k
    assert any(float(grad[k]) != 0.0 for k in keys)


@pytest.mark.slow
def test_sensitivity_cli_json_matches_forward_mode(setup, capsys):
    """Same observables, time and keys as the fixture: the CLI reuses its compile."""
    argv = ["sensitivity", "-", "--of", ",".join(OF), "--at", "2", "--wrt", ",".join(WRT), "--mode", "forward",
            "--json"]
    code = _run_cli(argv, setup["cfg"], capsys)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    out = json.loads(captured.out)
    assert list(out) == [f"{o}@2" for o in OF] + ["slack_crossings"]
    crossings = out.pop("slack_crossings")
    assert crossings["count"] == setup["sens"].slack_crossings and isinstance(crossings["count"], int)
    assert (crossings["first_time"] is None) == (crossings["count"] == 0)
    for i, o in enumerate(OF):
        assert list(out[f"{o}@2"]) == list(WRT)
        for k, key in enumerate(WRT):
            assert out[f"{o}@2"][key] == setup["j_fwd"][i, k]


def _run_cli(argv, cfg, capsys, tmp=None):
    import tempfile
    from pathlib import Path

    folder = Path(tempfile.mkdtemp())
    path = folder / "tiny.toml"
    path.write_text(cfg.to_toml())
    argv = [str(path) if a == "-" else a for a in argv]
    return cli.main(argv)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--of", "spin_rat", "--at", "1", "--wrt", "control.gain_hub"], "spin_rate"),
        (["--of", "hub_omega_b", "--at", "1", "--wrt", "control.gain_hub"], "component"),
        (["--of", "hub_omega_b.w", "--at", "1", "--wrt", "control.gain_hub"], "x, y, z"),
        (["--of", "spin_rate", "--at", "-1", "--wrt", "control.gain_hub"], ">= 0"),
        (["--of", "spin_rate", "--at", "soon", "--wrt", "control.gain_hub"], "--at"),
        (["--of", "spin_rate", "--at", "1", "--wrt", "control.gain_hubb"], "control.gain_hub"),
        (["--of", "spin_rate", "--at", "1", "--wrt", "main_tether.count"], "not a continuous"),
        (["--of", "spin_rate", "--at", "1", "--wrt", "main_tether.lenght"], "main_tether.length"),
    ],
)
def test_sensitivity_cli_bad_input_exits_2(argv, words, capsys):
    code = _run_cli(["sensitivity", "-", *argv], tiny_config(), capsys)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "error:" in err and words in err, err
    assert "Traceback" not in err


def test_api_bad_input():
    with pytest.raises(ConfigError, match="did you mean"):
        observables_fn(tiny_config(), wrt=["control.gain_hubb"])
    with pytest.raises(ConfigError, match="adjoint"):
        observables_fn(tiny_config(), wrt=["control.gain_hub"], adjoint="backward")
    with pytest.raises(ConfigError, match="mode"):
        sensitivity(tiny_config(), of="spin_rate", at=1.0, wrt="control.gain_hub", mode="sideways")
    with pytest.raises(ConfigError, match="tether index"):
        sensitivity(tiny_config(), of="tension_main.3", at=1.0, wrt="control.gain_hub")
    assert parse_observable("hub_omega_b.z") == ("hub_omega_b", 2)
    assert parse_observable("tension_main.1") == ("tension_main", 1)
