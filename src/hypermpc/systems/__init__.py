"""Simulated systems: MuJoCo simulators, dataset generators and control tasks."""
