"""Quadrotor with a rope-suspended payload: MuJoCo simulator and datasets."""

from hypermpc.systems.drone.sim import (
    ChainRope,
    DronePlant,
    DroneSimulator,
    TendonRope,
    build_drone_xml,
)

__all__ = ["DroneSimulator", "DronePlant", "TendonRope", "ChainRope", "build_drone_xml"]
