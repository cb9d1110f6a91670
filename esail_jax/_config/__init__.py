"""The configuration's implementation; its public face is :mod:`esail_jax.config`."""
