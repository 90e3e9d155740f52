"""The vessel: 3-DOF parameter sets and plant (Eq. 1-3), and the disturbances."""
