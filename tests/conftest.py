"""Shared pytest setup: the model is float64 everywhere (docs/model.md)."""

import jax

jax.config.update("jax_enable_x64", True)
