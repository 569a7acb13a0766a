"""Simulation: true kinematics, fields and scenarios, cameras, actuators, the closed loop."""
