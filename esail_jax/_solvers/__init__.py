"""The integration core (the one diffrax call) and its steppers: RK4, Rosenbrock-W, the shared-step block."""
