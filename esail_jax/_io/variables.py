"""The result variables a run reports: their dimensions, units and descriptions.

Plain tables, importable without JAX (``esail plot`` and the result file
writer read them); :func:`esail_jax._model.observables.observe` computes the values.
"""

import math

DIMS = {
    "sun_distance": (),
    "sun_distance_increment": (),
    "hub_sun_distance": (),
    "hub_sun_distance_increment": (),
    "hub_omega_b": ("axis",),
    "hub_omega_dot_b": ("axis",),
    "hub_spin_rate": (),
    "libration_angle": ("tether",),
    "tension_main": ("tether",),
    "tension_main_max": ("tether",),
    "tension_aux": ("aux",),
    "tension_cut": ("cut",),
    "remote_unit_distance": ("tether",),
    "anchor_force_b": ("tether", "axis"),
    "thrust_b": ("axis",),
    "r_cm_b": ("axis",),
    "r_ct_b": ("axis",),
    "torque_thrust_b": ("axis",),
    "torque_tension_b": ("axis",),
    "spin_rate": (),
    "nutation_angle": (),
    "coning_angle": ("tether",),
    "coning_angle_mean": (),
    "sail_angle": (),
    "sun_side": (),
    "energy": (),
    "angular_momentum": ("axis_inertial",),
    "linear_momentum": ("axis_inertial",),
    "constraint_residual": ("residual",),
    "control_torque": (),
    "control_force": ("tether",),
    "tether_length_main": ("tether",),
    "tether_length_aux": ("aux",),
    "slack_elements": (),
    "nutation_torque": (),
    "voltage": ("tether",),
    "solar_wind_speed": (),
    "electron_density": (),
    "electron_temperature": (),
    "node_position_b": ("tether", "node", "axis"),
    "node_position": ("tether", "node", "axis_inertial"),
    "aux_node_position_b": ("aux", "aux_node", "axis"),
    "aux_node_position": ("aux", "aux_node", "axis_inertial"),
    "cut_end_position_b": ("cut", "end", "axis"),
    "cut_end_position": ("cut", "end", "axis_inertial"),
    "cut_place": ("cut", "place"),
    "hub_frame": ("axis_inertial", "axis"),
    "sun_direction": ("axis_inertial",),
}

UNITS = {
    "sun_distance": "m",
    "sun_distance_increment": "m",
    "hub_sun_distance": "m",
    "hub_sun_distance_increment": "m",
    "hub_omega_b": "rad/s",
    "hub_omega_dot_b": "rad/s^2",
    "hub_spin_rate": "rad/s",
    "libration_angle": "rad",
    "tension_main": "N",
    "tension_main_max": "N",
    "tension_aux": "N",
    "tension_cut": "N",
    "remote_unit_distance": "m",
    "anchor_force_b": "N",
    "thrust_b": "N",
    "r_cm_b": "m",
    "r_ct_b": "m",
    "torque_thrust_b": "N m",
    "torque_tension_b": "N m",
    "spin_rate": "rad/s",
    "nutation_angle": "rad",
    "coning_angle": "rad",
    "coning_angle_mean": "rad",
    "sail_angle": "rad",
    "sun_side": "1",
    "energy": "J",
    "angular_momentum": "kg m^2/s",
    "linear_momentum": "kg m/s",
    "constraint_residual": "1",
    "control_torque": "N m",
    "control_force": "N",
    "tether_length_main": "m",
    "tether_length_aux": "m",
    "slack_elements": "1",
    "nutation_torque": "N m",
    "voltage": "V",
    "solar_wind_speed": "m/s",
    "electron_density": "m^-3",
    "electron_temperature": "eV",
    "node_position_b": "m",
    "node_position": "m",
    "aux_node_position_b": "m",
    "aux_node_position": "m",
    "cut_end_position_b": "m",
    "cut_end_position": "m",
    "cut_place": "1",
    "hub_frame": "1",
    "sun_direction": "1",
}

DESCRIPTIONS = {
    "sun_distance": "|R| from the Sun to the centre of mass of the whole E-sail",
    "sun_distance_increment": "|R(t)| - R0 (R0 = environment.sun_distance_au), computed without cancellation",
    "hub_sun_distance": "|R| from the Sun to the hub CM",
    "hub_sun_distance_increment": "|R_hub(t)| - R0, computed without cancellation (zero at t = 0)",
    "hub_omega_b": "hub angular velocity, body frame",
    "hub_omega_dot_b": "hub angular acceleration, body frame",
    "hub_spin_rate": "hub spin rate w_c about Xb",
    "libration_angle": "in-plane angle (YbZb) from anchor radius r_i to root tension T_i",
    "tension_main": "tension of each main tether's root element",
    "tension_main_max": "largest element tension along each main tether",
    "tension_aux": "largest element tension along each auxiliary tether",
    "remote_unit_distance": "distance of each remote unit from the hub's centre of mass",
    "tension_cut": "tension of each cut's outer piece, the part of the severed element beyond the cut (0 before the cut, and for a cut at a node)",
    "anchor_force_b": "force of each main tether on the hub at its anchor (Lagrange multiplier), body frame",
    "thrust_b": "resultant solar-wind thrust, body frame",
    "r_cm_b": "CM of tethers and remote units relative to the hub CM (34), body frame",
    "r_ct_b": "centre of thrust: point of the thrust's central axis closest to Ob, body frame",
    "torque_thrust_b": "(r_ct - r_cm) x F (36), body frame",
    "torque_tension_b": "sum_i r_i x T_i (37), body frame",
    "spin_rate": "E-sail spin rate w_t of the remote units about n (the spin sense shared with Xb)",
    "nutation_angle": "angle from hub Xb to the spin-plane normal n, 0 to pi",
    "coning_angle": "angle between each anchor-to-RU chord and the plane normal to n (+ along n)",
    "coning_angle_mean": "mean coning angle over main tethers",
    "sail_angle": "angle between n and the sun line (Sun to hub), 0 to pi",
    "sun_side": "+1 when n points away from the Sun (sail angle < 90 deg), -1 when towards it, 0 edge-on",
    "energy": "total mechanical energy less the reference orbit's constant (conserved without thrust/control)",
    "angular_momentum": "angular momentum about the system CM, inertial frame",
    "linear_momentum": "linear momentum relative to the reference orbit, inertial frame",
    "constraint_residual": "max |Phi| and max |Phi_q q'| of the hub constraints",
    "control_torque": "hub control torque about Xb",
    "control_force": "remote-unit control force along the spin direction n x b_i",
    "tether_length_main": "deployed (unstretched) main-tether length",
    "tether_length_aux": "unstretched auxiliary-tether length",
    "slack_elements": "number of main-tether elements with zero tension",
    "nutation_torque": "magnitude of the hub's nutation damping torque (across Xb)",
    "voltage": "voltage of each main tether (voltage_control)",
    "solar_wind_speed": "solar wind speed at the hub",
    "electron_density": "solar wind electron density at the hub",
    "electron_temperature": "solar wind electron temperature at the hub",
    "node_position_b": "main-tether node positions relative to the hub's centre of mass, hub frame (node 0 the anchor, the last the remote unit); with output.save_shape",
    "node_position": "main-tether node positions relative to the hub's centre of mass, along the inertial axes; with output.save_shape",
    "aux_node_position_b": "aux-tether node positions relative to the hub's centre of mass, hub frame (node 0 at remote unit i, the last at unit i+1); with output.save_shape and the ring",
    "aux_node_position": "aux-tether node positions relative to the hub's centre of mass, along the inertial axes; with output.save_shape and the ring",
    "cut_end_position_b": "the cut ends (inner: the hub-side part's, outer: the outer piece's) relative to the hub's centre of mass, hub frame; with output.save_shape and a cut",
    "cut_end_position": "the cut ends relative to the hub's centre of mass, along the inertial axes; with output.save_shape and a cut",
    "cut_place": "the severed tether, the severed element (from the hub) and 1 where an outer piece exists; -1, -1, 0 before the cut; with output.save_shape and a cut",
    "hub_frame": "the hub's body axes (columns Xb, Yb, Zb) along the inertial axes; Xb is the hub's spin axis; with output.save_shape",
    "sun_direction": "unit vector from the hub towards the Sun, along the inertial axes; with output.save_shape",
}

SHAPE = frozenset({"node_position_b", "node_position", "aux_node_position_b", "aux_node_position",
                   "cut_end_position_b", "cut_end_position", "cut_place", "hub_frame", "sun_direction"})
"""The variables saved only with ``output.save_shape`` (the aux ones with the ring, the cut ones with a cut)."""


def saved(structure) -> list[str]:
    """The names of the variables a run of ``structure`` saves, in :data:`DIMS` order."""
    def kept(name):
        if name not in SHAPE:
            return True
        if not structure.save_shape:
            return False
        return not ((name.startswith("aux_") and not structure.aux) or (name.startswith("cut_") and not structure.cuts))
    return [name for name in DIMS if kept(name)]


def sizes(structure) -> dict:
    """The length of each dimension (besides ``time``) for a run of ``structure``."""
    return {"axis": 3, "axis_inertial": 3, "tether": structure.count, "aux": structure.aux_count, "residual": 2,
            "cut": structure.cuts, "node": structure.main_elements + 1, "aux_node": structure.aux_elements + 1,
            "end": 2, "place": 3}


def saved_floats(structure, names=None) -> int:
    """Floats saved per saved time by a run of ``structure`` (of ``names`` only, if given)."""
    size = sizes(structure)
    return sum(math.prod(size[d] for d in DIMS[name]) for name in saved(structure) if names is None or name in names)
