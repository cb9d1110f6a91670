# %% [markdown]
# # Exploring esail_jax
#
# A walk through the simulator of an electric solar wind sail (Du, Zhu & Li,
# CNSNS 95 (2021) 105663): build a configuration in Python, simulate, plot,
# change a parameter and re-run **without recompiling**, take a gradient
# through the whole run, and run a small batched sweep.
#
# The settings are deliberately tiny (4 main tethers of 100 m, 2 elements
# each, a few simulated seconds) so the notebook runs in about a minute, most
# of it compiling. For the paper's case start from `es.default_config()` as
# it is (12 tethers of 10 km, 15 h).
#
# This notebook is generated from `examples/explore.py` (jupytext "percent"
# format): edit that file and run `python tests/test_notebook.py` to rebuild
# `examples/explore.ipynb`; `tests/test_notebook.py` executes it in a kernel.

# %%
import time

import jax
import numpy as np

import esail_jax as es
from esail_jax import plot as ep
from esail_jax import observables_fn

try:  # in Jupyter, show the returned matplotlib figures inline (es.plot never imports pyplot)
    get_ipython().run_line_magic("matplotlib", "inline")  # noqa: F821
except NameError:  # run as a plain script
    pass

# %% [markdown]
# ## 1. Build a configuration
#
# `es.default_config()` is the paper's Table 1; `replace` takes dotted keys
# and validates every value on the spot (a typo or an out-of-range value
# raises `es.ConfigError` naming the key). Every key, its units and range
# are in `docs/config.md`.

# %%
cfg = es.default_config().replace(**{
    "main_tether.count": 4,
    "main_tether.length": 100.0,        # m
    "main_tether.elements": 2,
    "aux_tether.elements": 1,
    "attitude.sail_angle_deg": 30.0,     # spin axis 30 deg from the Sun line
    "output.duration": 4.0,              # s
    "output.save_interval": 0.1,         # s
    "output.save_shape": True,           # every node's position too, for section 3's 3D view
    "output.progress": False,
    "solver.method": "tsit5",            # any explicit diffrax method (the default is rk4)
    "solver.rtol": 1e-6,
    "solver.atol": 1e-6,
})
print(f"{cfg.main_tether.count} tethers of {cfg.main_tether.length:g} m, "
      f"spin {cfg.hub.spin_rate} rad/s, sail angle {cfg.attitude.sail_angle_deg} deg")
try:
    cfg.replace(**{"main_tether.length": -1.0})
except es.ConfigError as err:
    print("refused:", err)

# %% [markdown]
# ## 2. Simulate
#
# `es.simulate` returns an `xarray.Dataset`: every observable against `time`
# (s), with units; `attrs` hold the status, the resolved config and step
# counts. The first call compiles the solve for this *structure* (tether
# count, element numbers, switches).

# %%
t0 = time.perf_counter()
ds = es.simulate(cfg)
first_wall = time.perf_counter() - t0
print(f"first run: {first_wall:.1f} s wall, {ds.attrs['compile_time']:.1f} s of it compiling (or loading from the cache)")
print(es.summary(ds))
ds

# %% [markdown]
# ## 3. Plot
#
# `es.plot` draws the paper's figure set (hours on the time axis,
# degrees for angles). `ep.figure(name, runs)` returns a matplotlib Figure;
# `ep.figure_set(ds, "figures/")` writes them all as PNGs (as `esail plot`
# does).

# %%
print(ep.available_figures(ds))
ep.figure("tensions", ds)

# %% [markdown]
# The sail itself, saved with `output.save_shape = true`: `ep.shape(ds, t)`
# draws it in 3D at the saved time nearest `t` (s), in the hub frame
# (`frame="hub"`, the spin axis up) or the inertial axes (`frame="inertial"`),
# each tether's bow from its straight line multiplied by the factor in the
# title, beside its true-scale profile. `ep.animate(ds, "sail.gif")` writes
# the 3D view over the run (`esail plot RUN.nc --shape` and `esail animate
# RUN.nc -o sail.gif` from the shell).

# %%
gif = ep.animate(ds, "explore_sail.gif", frames=20, dpi=60)
try:
    from IPython.display import Image, display

    display(Image(filename=str(gif)))
except ImportError:
    print("wrote", gif)
ep.shape(ds, 4.0, frame="inertial")

# %% [markdown]
# ## 4. Change a parameter and re-run without recompiling
#
# Every continuous number (masses, lengths, spin rate, voltage, sail
# angle, tolerances, gains...) is a traced JAX array, so a new value reuses
# the compiled solve: the second run compiles nothing and costs only the
# integration.

# %%
faster = cfg.replace(**{"hub.spin_rate": 0.006})
t0 = time.perf_counter()
ds_fast = es.simulate(faster)
second_wall = time.perf_counter() - t0
print(f"second run: {second_wall:.2f} s wall (first: {first_wall:.1f} s); "
      f"compiling: {ds_fast.attrs['compile_time']:.1f} s")
assert ds_fast.attrs["compile_time"] == 0.0, "a new parameter value must not recompile"
ep.figure("spin_rates", {"0.004 rad/s": ds, "0.006 rad/s": ds_fast})

# %% [markdown]
# ## 5. A gradient through the whole run
#
# `observables_fn(cfg, wrt=[...])` is a pure function from a dict of
# parameter values to the saved observables: `jax.grad`, `jax.jacfwd`,
# `jax.vmap` and `jax.jit` apply. Config keys are mapped with the chain rule
# (the sail-angle derivative is per degree). With two parameters, forward
# mode (`adjoint="forward"`, `jax.jacfwd`) is the cheaper choice; the default
# `adjoint="checkpoint"` serves `jax.grad` (reverse mode) for many parameters.
# Here: the final sail spin rate with respect to the initial spin rate and
# the sail angle, checked against the finite difference of the two runs above.

# %%
f = observables_fn(cfg, wrt=["hub.spin_rate", "attitude.sail_angle_deg"], adjoint="forward")
final_spin = lambda values: f(values)["spin_rate"][-1]  # noqa: E731
grad = jax.jit(jax.jacfwd(final_spin))(f.values0)
fd = float(ds_fast.spin_rate[-1] - ds.spin_rate[-1]) / (0.006 - 0.004)
print(f"d(final spin rate)/d(initial spin rate) = {float(grad['hub.spin_rate']):.6f}  (finite difference {fd:.6f})")
print(f"d(final spin rate)/d(sail angle) = {float(grad['attitude.sail_angle_deg']):.3e} rad/s per deg")
assert np.isclose(float(grad["hub.spin_rate"]), fd, rtol=1e-2)

# %% [markdown]
# ## 6. A small sweep
#
# `es.sweep(cfg, {key: values})` runs every member of one structure in one
# compiled, batched solve and returns one Dataset with a `sweep` dimension
# (and a coordinate per varied key); the plotting functions overlay its
# members.

# %%
sw = es.sweep(cfg, {"attitude.sail_angle_deg": [0.0, 30.0, 60.0]})
print(sw["status"].values, sw["attitude.sail_angle_deg"].values)
thrust_x = sw.thrust_b.sel(axis="x").isel(time=-1).values
print("thrust along the spin axis at the end (N):", thrust_x)
ep.figure("thrust", sw)
