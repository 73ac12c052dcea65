"""Simulated multirotors that speak MAVLink like PX4 SITL."""
