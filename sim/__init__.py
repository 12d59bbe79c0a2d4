"""uvms.sim: the plant (parameters, kinematics, dynamics, hydrodynamics, thrusters, contact, sensors, integrator)."""
