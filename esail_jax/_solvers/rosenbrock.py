"""Linearly implicit Rosenbrock-W stepping as a diffrax solver.

A W-method keeps its order with any matrix ``W`` in place of the exact
Jacobian, so ``W`` can be the part of the Jacobian that makes the problem
stiff: here the tethers' axial elastic forces, on the motions the hub's
constraints allow (:mod:`esail_jax._model.stiffness`). Its stability,
unlike its order, needs ``W`` close to the Jacobian on every rate that
the step does not resolve. Each step factors ``W`` once and solves one
linear system per stage; no Newton iteration, no dense Jacobian.

The method is ROS34PW2 (Rang & Angermann, BIT 45:761-787, 2005): four
stages, order 3 with an embedded order-2 estimate, stiffly accurate and
L-stable (the axial waves that an explicit method must resolve are damped
where the step is longer than their period). It is written in the
transformed variables of Hairer & Wanner (Solving ODEs II, IV.7, (7.25)),
``(1/(h gamma) - W) u_i = f(t0 + alpha_i h, y0 + sum_j a_ij u_j) + sum_j c_ij u_j / h + d_i h f_t``,
so no product with ``W`` is needed (``f_t`` an approximation of ``df/dt``, or zero). Dense output is the cubic Hermite
polynomial on the step's end values and rates; the rate at the end is
kept for the next step's first stage.
"""

import dataclasses
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._model import stiffness

_GAMMA = 0.43586652150845900
_ALPHA = np.array([
    [0.0, 0.0, 0.0, 0.0],
    [0.87173304301691801, 0.0, 0.0, 0.0],
    [0.84457060015369423, -0.11299064236484185, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
])
_GAMMAS = np.array([
    [_GAMMA, 0.0, 0.0, 0.0],
    [-0.87173304301691801, _GAMMA, 0.0, 0.0],
    [-0.90338057013044082, 0.054180672388095326, _GAMMA, 0.0],
    [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, _GAMMA],
])
_B = np.array([0.24212380706095346, -1.2232505839045147, 1.54526025533510214, _GAMMA])
_B_HAT = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.21793326075422950])


@dataclasses.dataclass(frozen=True)
class Tableau:
    """A Rosenbrock-W method in transformed form: ``a``, ``c`` (s x s), weights ``m``, ``m_err``, nodes
    ``alpha``, and ``d`` the weights of the time derivative ``h df/dt`` in each stage."""

    gamma: float
    a: tuple
    c: tuple
    m: tuple
    m_err: tuple
    alpha: tuple
    d: tuple
    order: int


def transformed(alpha, gammas, b, b_hat, order):
    """The :class:`Tableau` of a method given as ``(alpha_ij, gamma_ij, b, b_hat)`` (Hairer & Wanner's form)."""
    inv = np.linalg.inv(gammas)

    def tup(x):
        return tuple(map(tup, x)) if np.ndim(x) else float(x)

    return Tableau(
        gamma=float(gammas[0, 0]),
        a=tup(alpha @ inv),
        c=tup(np.diag(1.0 / np.diag(gammas)) - inv),
        m=tup(b @ inv),
        m_err=tup((b - b_hat) @ inv),
        alpha=tup(alpha.sum(axis=1)),
        d=tup(gammas.sum(axis=1)),
        order=order,
    )


ROS34PW2 = transformed(_ALPHA, _GAMMAS, _B, _B_HAT, order=3)

_G3 = 1.0685790213016289
ROS34PW3 = transformed(
    np.array([
        [0.0, 0.0, 0.0, 0.0],
        [2.5155456020628817, 0.0, 0.0, 0.0],
        [5.0777280103144085e-1, 7.5e-1, 0.0, 0.0],
        [1.3959081404277204e-1, -3.3111001065419338e-1, 8.2040559712714178e-1, 0.0],
    ]),
    np.array([
        [_G3, 0.0, 0.0, 0.0],
        [-2.5155456020628817, _G3, 0.0, 0.0],
        [-8.7991339217106512e-1, -9.6014187766190695e-1, _G3, 0.0],
        [-4.1731389379448741e-1, 4.1091047035857703e-1, -1.3558873204765276, _G3],
    ]),
    np.array([2.2047681286931747e-1, 2.7828278331185935e-3, 7.1844787635140066e-3, 7.6955588053404989e-1]),
    np.array([3.1300297285209688e-1, -2.8946895245112692e-1, 9.7646597959903003e-1, 0.0]),
    order=4,
)


def _weighted(coeffs, us):
    """``sum_j coeffs[j] us[j]`` over a PyTree of stage-stacked arrays ``us`` (leaves (s, ...), ``coeffs`` (s,))."""
    return jax.tree.map(lambda u: jnp.tensordot(coeffs, u, axes=1), us)


class Linearisation(eqx.Module):
    """How a solver gets ``W``: ``factor(t, y, args, shift) -> factors``, ``solve(factors, r, args) -> u``.

    ``u`` solves ``(shift I - W) u = r``; ``shift = 1 / (h gamma)`` (1/s).
    ``time_derivative(t, y, args)``, if given, is the matching part of
    ``df/dt`` (like ``W``, any approximation keeps the order; None: zero).
    A stiff force that moves with time (a growing rest length) needs it:
    without it the stages lag the force and the error test holds the step
    at a fraction of the stiff mode's period.
    """

    factor: Callable = eqx.field(static=True)
    solve: Callable = eqx.field(static=True)
    time_derivative: Callable | None = eqx.field(static=True, default=None)


TETHERS = Linearisation(stiffness.factor, stiffness.solve, stiffness.time_derivative)
"""``W`` = the tethers' tangent stiffness and damping held to the hub's constraints, for a single
:class:`~esail_jax._model.system.System`,
with the time derivative of the tethers' forces where their rest lengths grow (a deploying sail)."""


class RosenbrockW(diffrax.AbstractAdaptiveSolver):
    """A linearly implicit Rosenbrock-W diffrax solver; ``W`` from ``linearisation`` (default: the tethers').

    The solver state is the rate at the end of the last step (first same as
    last), recomputed after a jump. It is taken at ``y1`` before the
    after-step projection onto the hub constraints moves ``y1`` (by ~1e-12
    relative), so the next step's first stage sees the rate of a point that
    close to its start: far below any tolerance, and it saves a right-hand side.
    """

    tableau: ClassVar[Tableau]
    linearisation: Linearisation = eqx.field(static=True, default=TETHERS)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation

    def order(self, terms):
        return self.tableau.order

    def init(self, terms, t0, t1, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        tab, lin = self.tableau, self.linearisation
        h = t1 - t0
        f0 = jax.lax.cond(made_jump, lambda: terms.vf(t0, y0, args), lambda: solver_state)
        factors = lin.factor(t0, y0, args, 1.0 / (h * tab.gamma))
        f_t = None if lin.time_derivative is None else lin.time_derivative(t0, y0, args)
        n = len(tab.m)

        def stage(us, row):
            """Stage ``i``: its rate at ``y0 + sum_j a_ij u_j`` (``f0`` for the first), then ``u_i``."""
            i, a, c, alpha, d = row
            point = jax.tree.map(lambda y, w: y + w, y0, _weighted(a, us))
            rate = jax.lax.cond(i == 0, lambda: f0, lambda: terms.vf(t0 + alpha * h, point, args))
            rhs = jax.tree.map(lambda r, w: r + w / h, rate, _weighted(c, us))
            if f_t is not None:
                rhs = jax.tree.map(lambda r, g: r + d * h * g, rhs, f_t)
            u = lin.solve(factors, rhs, args)
            return jax.tree.map(lambda stack, x: stack.at[i].set(x), us, u), None

        # one scan over the stages, so the vector field and the solve are compiled once, not once a stage
        # row i of a and c: the weights of u_0 .. u_{i-1} (the strictly lower triangle)
        rows = (jnp.arange(n), jnp.asarray(np.tril(tab.a, -1)), jnp.asarray(np.tril(tab.c, -1)),
                jnp.asarray(tab.alpha), jnp.asarray(tab.d))
        stacked = jax.tree.map(lambda y: jnp.zeros((n,) + jnp.shape(y), jnp.result_type(y)), y0)
        us, _ = jax.lax.scan(stage, stacked, rows)
        y1 = jax.tree.map(lambda y, w: y + w, y0, _weighted(jnp.asarray(tab.m), us))
        y_error = _weighted(jnp.asarray(tab.m_err), us)
        f1 = terms.vf(t1, y1, args)
        k0, k1 = (jax.tree.map(lambda f: h * f, f) for f in (f0, f1))
        dense_info = dict(y0=y0, y1=y1, k0=k0, k1=k1)
        return y1, y_error, dense_info, f1, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


class Ros34PW2(RosenbrockW):
    """ROS34PW2: order 3 whatever ``W`` (embedded order 2), L-stable, stiffly accurate."""

    tableau: ClassVar[Tableau] = ROS34PW2


class Ros34PW3(RosenbrockW):
    """ROS34PW3: order 4 with the exact Jacobian, 3 with any ``W`` (embedded order 3); ``R(inf)`` = 0.63."""

    tableau: ClassVar[Tableau] = ROS34PW3
