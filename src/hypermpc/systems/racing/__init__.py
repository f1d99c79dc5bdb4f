"""Closed-loop racing: a simulated lab car (slipx double track) driven by a Frenet MPC."""
