# %% [markdown]
# # Sail angle x spin-plane offset: nutation and mean thrust (one compiled sweep)
#
# The paper's sail (Table 1: 12 main tethers of 10 km with the auxiliary
# ring) at a reduced discretisation (2 elements per main tether, 1 per aux
# tether), swept over the initial sail angle and the position of the spin
# plane on the hub (the paper's configurations I, II, III are offsets of
# -0.5, 0, +0.5 m). One `es.sweep` call: every member shares one compile and
# is integrated in batches; the result is one `xarray.Dataset` with a `sweep`
# dimension whose coordinates are the two varied keys.
#
#     python examples/sweep_angle_offset.py                    # 7 x 5 members, 600 s each
#     python examples/sweep_angle_offset.py --quick            # 3 x 3 members, 60 s (a smoke test)
#
# Writes `sweep_angle_offset.nc` and `sweep_angle_offset.png` (two heat maps)
# into `--out` (default: the current directory).

# %%
import argparse
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import esail_jax as es
from esail_jax import sweep

# %%
parser = argparse.ArgumentParser(description="sail angle x spin-plane offset sweep")
parser.add_argument("--quick", action="store_true", help="3 x 3 members, 60 s")
parser.add_argument("--duration", type=float, help="simulated seconds (default 600, quick 60)")
parser.add_argument("--out", default=".", help="output folder")
args, _ = parser.parse_known_args()

angles = [0.0, 30.0, 60.0] if args.quick else [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
offsets = [-0.5, 0.0, 0.5] if args.quick else [-0.5, -0.25, 0.0, 0.25, 0.5]
duration = args.duration or (60.0 if args.quick else 600.0)

cfg = es.default_config().replace(**{
    "main_tether.elements": 2,
    "aux_tether.elements": 1,
    "solver.rtol": 1e-7,
    "solver.atol": 1e-7,
    "output.duration": duration,
    "output.save_interval": duration / 20,
    "output.progress": False,
})

# %%
ds = sweep(cfg, {"attitude.sail_angle_deg": angles, "attitude.spin_plane_offset": offsets}, progress=True)
print(f"{ds.sizes['sweep']} members in {ds.attrs['wall_time']:.1f} s; status:",
      {s: int((ds.status == s).sum()) for s in np.unique(ds.status.values)})

# %% [markdown]
# Observables per member: the nutation amplitude (peak-to-peak of the angle
# from the hub axis `Xb` to the spin-plane normal over the run) and the mean
# thrust magnitude. Failed members are NaN after their `t_end`, so `nanmax`/
# `nanmean` use what they reached.

# %%
nutation = np.degrees(ds.nutation_angle.max("time", skipna=True) - ds.nutation_angle.min("time", skipna=True))
thrust = np.sqrt((ds.thrust_b**2).sum("axis", skipna=False)).mean("time", skipna=True)

grid = (len(angles), len(offsets))  # Cartesian product, first key slowest
maps = {
    "nutation amplitude (deg)": nutation.values.reshape(grid),
    "mean thrust (mN)": 1e3 * thrust.values.reshape(grid),
}

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
for ax, (title, values) in zip(axes, maps.items()):
    image = ax.pcolormesh(offsets, angles, values, shading="nearest", cmap="viridis")
    ax.set_xlabel("spin-plane offset along Xb (m)")
    ax.set_ylabel("initial sail angle (deg)")
    ax.set_title(title)
    fig.colorbar(image, ax=ax)
fig.suptitle(f"paper's sail (12 x 10 km, reduced discretisation), {duration:g} s")
os.makedirs(args.out, exist_ok=True)
png = os.path.join(args.out, "sweep_angle_offset.png")
fig.savefig(png, dpi=120)
es.write_dataset(ds, os.path.join(args.out, "sweep_angle_offset.nc"))
print("written", png)
