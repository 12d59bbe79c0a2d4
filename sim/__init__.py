"""uvms.sim: the plant (parameters, dynamics, hydrodynamics, thrusters, contact, sensors)."""
