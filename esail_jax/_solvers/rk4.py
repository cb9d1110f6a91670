"""The classical fourth-order Runge-Kutta method, adaptive, for spectra on the imaginary axis.

The tethers' axial modes are undamped oscillations (eigenvalues on the
imaginary axis up to ~17 rad/s for the paper's 1 km elements), and from the
spinning equilibrium they are not excited, so an explicit method's step is
set by how far up the imaginary axis its stability region reaches per
evaluation of the vector field: ``2 sqrt 2`` for four evaluations here
(0.71 per evaluation), against 3.70 / 13 = 0.28 for Dopri8 and
``sqrt 3 / 3`` = 0.58 for Bogacki-Shampine 3/2 (docs/model.md section 4).

The embedded third-order solution replaces the last stage ``f(y_n + h k_3)``
by the first same as last ``f(y_{n+1})`` (``b_hat = (1/6, 1/3, 1/3, 0, 1/6)``),
so the error estimate costs no evaluation; dense output is diffrax's
third-order Hermite interpolation.
"""

from typing import ClassVar

import diffrax
import equinox.internal as eqxi
import numpy as np

_TABLEAU = diffrax.ButcherTableau(
    a_lower=(
        np.array([1 / 2]),
        np.array([0.0, 1 / 2]),
        np.array([0.0, 0.0, 1.0]),
        np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    ),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6, 0.0]),
    b_error=np.array([0.0, 0.0, 0.0, 1 / 6, -1 / 6]),
    c=np.array([1 / 2, 1 / 2, 1.0, 1.0]),
)


class RK4(diffrax.AbstractERK):
    """Classical RK4 (order 4) with an embedded order-3 estimate from its first-same-as-last stage."""

    tableau: ClassVar[diffrax.ButcherTableau] = _TABLEAU
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        del terms
        return 4


eqxi.doc_remove_args("scan_kind")(RK4.__init__)


IMAGINARY_LIMIT = 2.0 * np.sqrt(2.0)
"""How far up the imaginary axis RK4's stability region reaches: ``|R(iy)| <= 1`` for ``y <= 2 sqrt 2``
(``|R(iy)|^2 = 1 - y^6 / 72 + y^8 / 576``). Beyond it an undamped mode grows (1.5x per step at
``y = 3``), and the step-size controller rejects the step."""

HALF_DISK_LIMIT = 2.6156
"""The radius of the largest half-disk of the left half-plane inside RK4's stability region (its
boundary comes closest to the origin at 122.7 deg, 2.61559): where damping moves the modes off the
imaginary axis, a step with ``h |lambda| <= 2.6156`` is stable whatever their angle."""

REAL_LIMIT = 2.7853
"""How far along the negative real axis RK4's stability region reaches (``R(-2.78529) = 1``)."""
