"""The model: element and hub kernels, the assembled system, its vector field, stiffness, starts, observables, deployment."""
