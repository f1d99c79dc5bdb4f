"""Quadrotor with a rope-suspended payload: MuJoCo simulator and datasets."""

from hypermpc.systems.drone.data import generate_drone_data, generate_episodes
from hypermpc.systems.drone.sim import (
    CHAIN,
    TENDON,
    DronePlant,
    DroneSimulator,
    Rope,
    build_drone_xml,
)

__all__ = ["DroneSimulator", "DronePlant", "Rope", "TENDON", "CHAIN", "build_drone_xml",
           "generate_episodes", "generate_drone_data"]
