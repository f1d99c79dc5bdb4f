"""Pendulum with gear backlash: MuJoCo simulator, datasets, swing-up task, declaration."""

from hypermpc.systems.pendulum.data import generate_episodes, generate_pendulum_data
from hypermpc.systems.pendulum.sim import PendulumPlant, PendulumSimulator, build_pendulum_xml

__all__ = ["PendulumSimulator", "PendulumPlant", "build_pendulum_xml", "generate_episodes",
           "generate_pendulum_data"]
