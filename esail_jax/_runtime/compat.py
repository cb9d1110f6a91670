"""Dependency compatibility: the package's one change to a dependency's private state.

diffrax's run-time input checks, traced as NaN-producing checks while a solve
is traced, so that the compiled solve holds no host callback and JAX's
persistent compilation cache accepts it. Scoped to the trace, restored
after, loud when the private names are gone, equinox bounded in
pyproject.toml (``tests/test_patches.py`` checks all three).
"""

from __future__ import annotations

import contextlib

__all__ = ["EQUINOX_NAMES", "input_checks_as_nan"]

EQUINOX_NAMES = ("EQX_ON_ERROR", "branched_error_if_impl_jit", "branched_error_if_impl")
"""The private names of ``equinox._errors`` that :func:`input_checks_as_nan` reads or sets."""


@contextlib.contextmanager
def input_checks_as_nan():
    """While diffrax traces a solve, its run-time input checks give NaNs instead of calling the host.

    ``diffeqsolve`` checks with ``equinox.error_if`` that ``(t1 - t0) dt0 >= 0``
    and that the save times lie in ``[t0, t1]``; with traced times these are
    host callbacks, which JAX's persistent compilation cache refuses
    (:mod:`esail_jax._runtime.compilation`). The configuration guarantees both, and a
    check that ever failed would still show: a NaN first step fails the
    solve (every attempt rejected), NaN save times leave the saves
    non-finite.

    This is the package's one change to a dependency's private state
    (equinox >= 0.11, < 0.14, bounded in pyproject.toml): for the trace
    only, and only where the process default is ``"raise"``,
    ``equinox._errors.EQX_ON_ERROR`` (the default ``error_if`` reads when
    traced) is ``"nan"`` and ``equinox._errors.branched_error_if_impl_jit``
    (the jitted check, whose trace cache would otherwise keep the NaN
    checks for every later caller with the same message and shapes) is a
    fresh copy; both are restored after. Raises ``RuntimeError`` naming
    equinox and its version if either name is gone (tests/test_patches.py
    checks the effect and that nothing leaks).
    """
    import equinox
    import equinox._errors as errors

    missing = [name for name in EQUINOX_NAMES if not hasattr(errors, name)]
    if missing:
        raise RuntimeError(
            f"equinox {equinox.__version__} has no {', '.join('equinox._errors.' + n for n in missing)}, which "
            "esail_jax sets while diffrax traces a solve (esail_jax._runtime.compat.input_checks_as_nan); "
            "install equinox < 0.14"
        )
    old = errors.EQX_ON_ERROR, errors.branched_error_if_impl_jit
    if old[0] != "raise":
        yield
        return
    errors.EQX_ON_ERROR = "nan"
    impl = errors.branched_error_if_impl
    errors.branched_error_if_impl_jit = equinox.filter_jit(lambda *args, **kw: impl(*args, **kw))  # its own cache
    try:
        yield
    finally:
        errors.EQX_ON_ERROR, errors.branched_error_if_impl_jit = old
