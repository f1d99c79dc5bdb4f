"""hypermpc: Hyper Prediction Models and HyperMPC.

Learn trajectories of an analytic model's parameters over the MPC horizon from the recent
history and the planned controls (Węgrzynowski et al., CoRL 2025). See the README.
"""

__version__ = "0.1.0"
