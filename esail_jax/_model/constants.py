"""Physical constants (SI, CODATA 2018) and the Sun's parameters used by the model."""

MU_SUN = 1.32712440018e20  # m^3/s^2, heliocentric gravitational parameter
AU = 1.495978707e11  # m
PROTON_MASS = 1.67262192369e-27  # kg
ELEMENTARY_CHARGE = 1.602176634e-19  # C
VACUUM_PERMITTIVITY = 8.8541878128e-12  # F/m
