"""Setpoint output: the thrust model, the rate and actuator adapters, motor-lag lead."""
