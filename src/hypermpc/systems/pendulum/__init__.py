"""Pendulum with gear backlash: MuJoCo simulator and dataset generator (reference §3.1–3.2)."""

from hypermpc.systems.pendulum.sim import PendulumSimulator, build_pendulum_xml, generate_episodes

__all__ = ["PendulumSimulator", "build_pendulum_xml", "generate_episodes"]
