"""The package's one change to a dependency's private state (compat.input_checks_as_nan): it has
the effect it is there for, nothing of it outlasts the trace it wraps, and it fails loudly, naming
the dependency, when a private name it needs is gone."""

import equinox as eqx
import equinox._errors as errors
import jax
import pytest

from esail_jax._runtime import compat


def _check(x):
    return eqx.error_if(x, x < 0, "negative")


def _same_check(x):  # another function with the same check: equinox caches the check's trace
    return eqx.error_if(x, x < 0, "negative")


def test_error_checks_give_nan_inside_and_raise_after():
    """Inside the context a failing equinox check traced under jit gives NaN, not a host callback;
    afterwards the same check (message and shapes) traced anew raises again: if equinox stops
    reading the patched name, or its trace cache kept the NaN version, this fails."""
    with compat.input_checks_as_nan():
        inside = jax.jit(_check)
        assert bool(jax.numpy.isnan(inside(-1.0)))
    assert errors.EQX_ON_ERROR == "raise"
    with pytest.raises(Exception, match="negative"):
        jax.block_until_ready(jax.jit(_same_check)(-1.0))


@pytest.mark.parametrize("name", compat.EQUINOX_NAMES)
def test_missing_private_name_fails_with_the_dependency_named(monkeypatch, name):
    monkeypatch.delattr(errors, name)
    with pytest.raises(RuntimeError, match=rf"equinox \S+ has no equinox._errors.{name}"):
        with compat.input_checks_as_nan():
            pass
