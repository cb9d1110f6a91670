"""Small contractions written for XLA:CPU.

XLA:CPU runs every dot as a kernel of its own, which for the model's
shapes (an inner dimension of 3 or 4) costs several microseconds, more than
the arithmetic around it. Written as a few broadcast products, the same
contraction fuses with its neighbours (docs/performance.md, "One
right-hand side").
"""

from .._runtime import precision  # noqa: F401  (float64 on)


def small_matmul(a, b):
    """``a @ b`` (i, ...) for ``a`` (i, k), ``b`` (k, ...) with a short inner dimension k, as k broadcast products."""
    column = (slice(None),) + (None,) * (b.ndim - 1)
    return sum(a[:, k][column] * b[k] for k in range(a.shape[1]))
