"""The drivers: single runs, failure checks, gradients, tuning, sweeps."""
