"""Batched sweeps: planning, one block on one device, the local devices, a Dask cluster, the Dataset."""
