"""XLA:CPU's thread pool for a process that integrates one run at a time.

XLA:CPU sizes its intra-op thread pool once, when JAX's CPU backend
starts: ``NPROC`` threads where that environment variable is set, else one
per core the process may use (and never fewer than the CPU devices). A
single run's program is a loop of small kernels (a right-hand side of the
paper's sail is ~50 of them, 10-15 us in all), and there a second thread
costs more in hand-offs than it gains: on the 2-core machine one thread
integrated the 4 x 8 lumped sail 1.6x faster, the 12 x 20 one, a
Rosenbrock-W run and a deployment 1.2-1.3x, and the paper's sail as fast
(docs/performance.md). A sweep's block of members has kernels large enough
to share: one thread made a 256-member block on one device 1.4x slower.

So the command line's single-run commands (``esail run``, ``esail resume``)
start XLA with one thread, unless ``NPROC`` is set or JAX is already
imported in the process (then its backend may have started, and the
setting would only leak into child processes). Sweeps, tuning and the
library keep XLA's choice; a script or notebook that integrates single
runs gains the same by setting ``NPROC=1`` before it imports JAX.
"""

import os
import sys

SINGLE_RUN_THREADS = "1"
"""XLA:CPU's intra-op threads for a process of single runs (``NPROC``)."""


def for_single_runs(environ=os.environ, modules=sys.modules) -> str | None:
    """Set ``NPROC`` to :data:`SINGLE_RUN_THREADS` in ``environ`` unless it is set or ``"jax"`` is in
    ``modules``; return the value now set (None: left unset)."""
    if "NPROC" not in environ and "jax" not in modules:
        environ["NPROC"] = SINGLE_RUN_THREADS
    return environ.get("NPROC")
