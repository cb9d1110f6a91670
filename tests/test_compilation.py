"""Compiling once (esail_jax._runtime.compilation): the persistent cache, its setting, and what keeps a solve cacheable."""

import json
import os
import subprocess
import sys

import diffrax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._runtime import compilation
from esail_jax._solvers.integrate import Controls, SolverOptions, integrate
from sails import small_sail

CHILD = """
import json, sys
import jax
hits = []
jax.monitoring.register_event_listener(lambda event, **kw: hits.append(event) if event.endswith("cache_hits") else None)
import esail_jax as es
ds = es.simulate(es.load_config(sys.argv[1]), progress=False)
print(json.dumps({"hits": len(hits), "status": ds.attrs["status"], "steps": ds.attrs["num_steps"],
                  "spin": ds.spin_rate.values.tolist(), "tension": ds.tension_main.values.ravel().tolist()}))
"""


def _fresh_process(path, cache):
    """Simulate the config file ``path`` in a new Python process with ``ESAIL_JAX_CACHE=cache``: its report."""
    env = {**os.environ, "ESAIL_JAX_CACHE": str(cache)}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", CHILD, str(path)], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_new_process_loads_the_compiled_run_from_the_cache(tmp_path):
    """A run compiled here (or loaded: tests/test_checkpoint.py runs the same structure) is in the suite's
    cache; a fresh Python process pointed at that cache loads its solve (JAX's cache-hit events) and
    computes bitwise the same run. It could not if the solve held a host callback (JAX refuses to cache
    those: diffrax's input checks, a watch inside the solve)."""
    cfg = small_sail(**{"output.duration": 40.0, "output.save_interval": 1.0})
    here = es.simulate(cfg)
    path = tmp_path / "run.toml"
    path.write_text(cfg.to_toml())
    child = _fresh_process(path, compilation.cache_directory())
    assert child["status"] == "ok" and child["hits"] >= 1, child["hits"]
    assert child["steps"] == here.attrs["num_steps"]
    assert child["spin"] == here.spin_rate.values.tolist()
    assert child["tension"] == here.tension_main.values.ravel().tolist()


@pytest.mark.parametrize("setting, jax_directory, expected", [
    (None, None, compilation.default_directory()),
    ("", None, compilation.default_directory()),
    ("off", None, None), ("OFF", None, None), ("0", None, None), ("false", None, None), (" no ", None, None),
    ("/data/xla", None, "/data/xla"),
    ("~/xla", None, os.path.expanduser("~/xla")),
    ("off", "/jax/own", "/jax/own"), (None, "/jax/own", "/jax/own"),
])
def test_the_setting_chooses_the_directory(setting, jax_directory, expected):
    """``ESAIL_JAX_CACHE``: unset or empty, the user cache; off-words, none; a path, that path; a directory
    the user gave JAX (``JAX_COMPILATION_CACHE_DIR``) is left alone."""
    assert compilation.chosen_directory(setting, jax_directory) == expected


@pytest.mark.parametrize("setting, threads, expected", [
    ("/data/xla", "1", "/data/xla-threads1"), ("/data/xla/", " 2 ", "/data/xla-threads2"),
    ("/data/xla", "", "/data/xla"), ("off", "1", None),
    (None, "1", compilation.default_directory() + "-threads1"),
])
def test_a_set_thread_count_has_a_directory_of_its_own(setting, threads, expected):
    """``NPROC`` fixes the round-off of what XLA compiles, and JAX's cache keys do not hold it."""
    assert compilation.chosen_directory(setting, None, threads) == expected
    assert compilation.chosen_directory(setting, "/jax/own", threads) == "/jax/own"


def test_the_default_directory_is_the_users_cache():
    assert compilation.default_directory().startswith(os.path.expanduser("~")) or "XDG_CACHE_HOME" in os.environ
    assert compilation.default_directory().endswith(os.path.join("esail_jax", "xla"))


def test_the_suite_runs_with_its_own_cache():
    """tests/conftest.py points the cache at the suite's directory before esail_jax is imported."""
    expected = compilation.chosen_directory(os.environ["ESAIL_JAX_CACHE"], None, os.environ.get("NPROC"))
    assert compilation.cache_directory() == expected


FLAGS = " ".join(compilation.CODEGEN_FLAGS)


@pytest.mark.parametrize("xla_flags, setting, version, expected", [
    ("", None, "0.10.2", FLAGS),
    ("--xla_force_host_platform_device_count=4", None, "0.10.0",
     "--xla_force_host_platform_device_count=4 " + FLAGS),
    ("--xla_cpu_use_fusion_emitters=true", None, "0.10.2", "--xla_cpu_use_fusion_emitters=true"),
    ("--xla_llvm_disable_expensive_passes=false", None, "0.10.2", "--xla_llvm_disable_expensive_passes=false"),
    ("", "default", "0.10.2", ""), ("", " Default ", "0.10.2", ""),
    ("", None, "0.9.1", ""), ("", None, "0.11.0", ""), ("", None, "unknown", ""),
])
def test_the_codegen_flags_are_added_where_measured_and_not_asked_otherwise(xla_flags, setting, version, expected):
    """XLA aborts on an unknown flag: only the measured jaxlib versions get them; a flag the user set, or
    ESAIL_JAX_CODEGEN=default, wins."""
    assert compilation.codegen_flags(xla_flags, setting, version) == expected


def test_the_codegen_flags_are_in_effect_in_this_process():
    """Set at import, before the backend started (the suite's process is the measured jaxlib)."""
    from importlib import metadata

    if not compilation.CODEGEN_JAXLIB[0] <= tuple(int(p) for p in metadata.version("jaxlib").split(".")[:2]) \
            < compilation.CODEGEN_JAXLIB[1]:
        pytest.skip("a jaxlib outside the measured versions gets XLA's defaults")
    for flag in compilation.CODEGEN_FLAGS:
        assert flag in os.environ["XLA_FLAGS"].split()


def _decay(t, y, args):
    return -y


def _unchanged(t0, t1, y0, y1, y_error, args, solver_state):
    return y1, y_error, solver_state


def _value(t, y, args):
    return {"y": y}


@pytest.mark.parametrize("dt0", [-0.1, 0.1])
def test_a_failed_input_check_fails_the_solve(dt0):
    """diffrax's run-time input checks give NaNs instead of a host callback: a negative first step (which
    the configuration refuses) makes the step NaN, every attempt is rejected and the solve fails
    (``max_steps``) rather than integrating backwards."""
    options = SolverOptions(method="tsit5", max_steps=50)
    controls = Controls(duration=1.0, dt0=dt0, rtol=1e-8, atol=1e-8)
    sol = integrate(_decay, jnp.ones(3), None, 0.0, 1.0, jnp.linspace(0.0, 1.0, 3), _value,
                    options=options, controls=controls, after=_unchanged)
    if dt0 < 0:
        assert sol.result != diffrax.RESULTS.successful and float(sol.t_end) < 1.0
    else:
        assert sol.result == diffrax.RESULTS.successful
        np.testing.assert_allclose(sol.observables["y"][:, 0], np.exp(-np.linspace(0.0, 1.0, 3)), rtol=1e-7)


class TestCompileClock:
    def test_overlapping_spans_count_once(self):
        clock = compilation.CompileClock()
        clock.spans = [(0.0, 2.0), (1.0, 3.0), (5.0, 6.0), (5.5, 5.7)]
        assert clock.seconds == 4.0

    def test_it_records_a_compile(self):
        import jax

        clock = compilation.CompileClock()
        with clock.timing():
            jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.5)(jnp.arange(7.0)).block_until_ready()
        outside = clock.seconds
        assert outside > 0.0 and clock.loaded == 0
        jax.jit(lambda x: jnp.cos(x) - 2.0)(jnp.arange(5.0)).block_until_ready()  # not timed
        assert clock.seconds == outside


class TestStoredPrograms:
    """compilation.stored: a function's lowered program is kept in the store and a later process (here a
    fresh wrapper, whose memory of programs is empty) calls it without tracing, with bitwise the same
    results; what has no stable key is an ordinary jit."""

    @staticmethod
    def _counted():
        traces = []

        def damped(scale, state):
            traces.append(1)
            return {"y": state["x"] * jnp.exp(-scale["rate"] * state["t"]), "label": (state["x"].sum(),)}

        return traces, damped

    def test_a_second_process_calls_the_stored_program_without_tracing(self):
        traces, damped = self._counted()
        args = ({"rate": jnp.asarray(0.3), "name": "case"}, {"x": jnp.arange(4.0), "t": jnp.asarray(2.0)})
        first = compilation.stored(damped)(*args)
        assert len(traces) == 1
        files = sorted(compilation.store_directory().glob("*damped*.bin"))
        assert files, "the program was not stored"
        second = compilation.stored(damped)(*args)  # a new wrapper: what a new process has
        assert len(traces) == 1  # loaded, not traced
        np.testing.assert_array_equal(second["y"], first["y"])
        np.testing.assert_allclose(second["y"], np.arange(4.0) * np.exp(-0.3 * 2.0), rtol=1e-15)  # XLA's exp
        again = compilation.stored(damped)({"rate": jnp.asarray(0.5), "name": "case"}, args[1])
        assert len(traces) == 1  # a new traced value: the same program
        np.testing.assert_allclose(again["y"], np.arange(4.0) * np.exp(-1.0), rtol=1e-15)

    def test_a_new_static_value_or_shape_is_a_new_program(self):
        traces, damped = self._counted()
        call = compilation.stored(damped)
        call({"rate": jnp.asarray(0.3), "name": "a"}, {"x": jnp.arange(4.0), "t": jnp.asarray(2.0)})
        call({"rate": jnp.asarray(0.3), "name": "b"}, {"x": jnp.arange(4.0), "t": jnp.asarray(2.0)})
        call({"rate": jnp.asarray(0.3), "name": "b"}, {"x": jnp.arange(5.0), "t": jnp.asarray(2.0)})
        assert len(traces) == 3

    def test_a_callable_static_input_is_not_stored(self):
        traces, damped = self._counted()
        before = set(compilation.store_directory().glob("*.bin")) if compilation.store_directory().exists() else set()
        args = ({"rate": jnp.asarray(0.3), "law": lambda v: v}, {"x": jnp.arange(3.0), "t": jnp.asarray(1.0)})
        out = compilation.stored(damped)(*args)
        compilation.stored(damped)(*args)
        assert len(traces) == 2  # traced in each "process"
        assert set(compilation.store_directory().glob("*.bin")) == before
        np.testing.assert_allclose(out["y"], np.arange(3.0) * np.exp(-0.3), rtol=1e-15)

    def test_a_damaged_file_is_replaced(self, caplog):
        traces, damped = self._counted()
        args = ({"rate": jnp.asarray(0.7), "name": "damaged"}, {"x": jnp.arange(2.0), "t": jnp.asarray(1.0)})
        compilation.stored(damped)(*args)
        (path,) = [p for p in compilation.store_directory().glob("*damped*.bin")
                   if p.stat().st_mtime >= max(q.stat().st_mtime for q in compilation.store_directory().glob("*.bin"))]
        path.write_bytes(b"not a program")
        out = compilation.stored(damped)(*args)
        assert len(traces) == 2 and "ignoring the stored program" in caplog.text
        np.testing.assert_allclose(out["y"], np.arange(2.0) * np.exp(-0.7), rtol=1e-15)
        compilation.stored(damped)(*args)
        assert len(traces) == 2  # the replacement loads
