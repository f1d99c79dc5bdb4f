"""Quadrotor with a rope-suspended payload: the MuJoCo simulator of the drone experiments.

:class:`DroneSimulator` steps the scene of :mod:`hypermpc.systems.drone._scene` (reference
§4.1, with the departures listed there) one sample at a time; :class:`DronePlant` is the
same simulator behind the closed loop's :class:`~hypermpc.mpc.closed_loop.Plant`.

State, as recorded and observed (13 numbers, the analytic model's convention):
``[x, y, z, qw, qx, qy, qz, vx, vy, vz, bx, by, bz]`` = the vehicle's centre of mass in the
world (m), its unit quaternion w-x-y-z (body → world), its world-frame velocity (m/s) and
its body-frame angular velocity (rad/s): the free joint's ``qpos[0:7]``, ``qvel[0:6]``.

The constants of the scene (masses, arms, the yaw coefficient, gravity, inertia) are
re-exported here. The datasets are generated in :mod:`hypermpc.systems.drone.data`.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from hypermpc.mpc.closed_loop import Plant
from hypermpc.systems.drone._scene import (
    ALLOCATION,
    COM_HEIGHT,
    GRAVITY,
    MAX_THRUST,
    PAYLOAD_MASS,
    PITCH_ARM,
    ROLL_ARM,
    ROPE_SOLIMP,
    ROPE_SOLREF,
    STATE_NAMES,
    VEHICLE_INERTIA,
    VEHICLE_MASS,
    YAW_COEFFICIENT,
    ChainRope,
    TendonRope,
    _check_rope_length,
    _substeps,
    as_rope,
    build_drone_xml,
)

__all__ = [
    "GRAVITY", "VEHICLE_MASS", "PAYLOAD_MASS", "ROLL_ARM", "PITCH_ARM", "YAW_COEFFICIENT",
    "MAX_THRUST", "COM_HEIGHT", "VEHICLE_INERTIA", "ALLOCATION", "ROPE_SOLREF", "ROPE_SOLIMP",
    "STATE_NAMES", "TendonRope", "ChainRope", "as_rope", "build_drone_xml", "DroneSimulator",
    "DronePlant",
]


def _vector(name: str, value, size: int) -> np.ndarray:
    out = np.asarray(value, dtype=float)
    if out.shape != (size,) or not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
    return out


class DroneSimulator:
    """The quadrotor and its payload, stepped at the sample time with thrusts held within it.

    Args:
        rope_length: ``L``, m (>= 1e-3; 0.01 gives a payload that moves with the vehicle).
        rope: ``"tendon"`` (the paper's massless rope), ``"chain"`` or a rope object.
        timestep: physics step, s (1e-3 for the datasets, 1e-4 for MPC evaluation; §4.1).
        sample_time: control/observation period, s (an integer multiple of ``timestep``).
        payload_mass: kg.

    The rope force, tension and payload are read at the current state under the thrusts of
    the sample just ended (after :meth:`reset`: the hover thrusts ``g · total mass / 4``).
    After construction the vehicle hovers at rest at ``(0, 0, 2)`` with the payload hanging.
    """

    def __init__(self, rope_length: float = 1.0, rope: str | TendonRope | ChainRope = "tendon",
                 *, timestep: float = 1e-3, sample_time: float = 0.01,
                 payload_mass: float = PAYLOAD_MASS) -> None:
        self.rope = as_rope(rope)
        self.timestep, self.sample_time, self.payload_mass = timestep, sample_time, payload_mass
        self.substeps = _substeps(sample_time, timestep)
        self._build(rope_length)
        self.reset([0.0, 0.0, 2.0, 1.0] + [0.0] * 9)

    def _build(self, rope_length: float) -> None:
        m = self.model = mujoco.MjModel.from_xml_string(
            build_drone_xml(rope_length, self.rope, self.timestep, self.payload_mass))
        self.data = mujoco.MjData(m)
        self._rope_length = float(rope_length)
        obj = mujoco.mjtObj
        joint = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, "vehicle")
        self._qpos, self._dof = int(m.jnt_qposadr[joint]), int(m.jnt_dofadr[joint])
        motors = [mujoco.mj_name2id(m, obj.mjOBJ_ACTUATOR, f"motor{i}") for i in range(1, 5)]
        if motors != list(range(motors[0], motors[0] + 4)):  # build_drone_xml's order
            raise RuntimeError(f"the motors are not consecutive actuators: {motors}")
        self._ctrl = slice(motors[0], motors[0] + 4)
        self._hover = GRAVITY * float(m.body_mass.sum()) / 4
        self._payload = mujoco.mj_name2id(m, obj.mjOBJ_BODY, "payload")
        if isinstance(self.rope, TendonRope):
            self._tendon = mujoco.mj_name2id(m, obj.mjOBJ_TENDON, "rope")
            slide = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, "payload_x")  # then y, z
            self._payload_qpos, self._payload_dof = (int(m.jnt_qposadr[slide]),
                                                     int(m.jnt_dofadr[slide]))
            sensor = mujoco.mj_name2id(m, obj.mjOBJ_SENSOR, "rope_tension")
            self._tension = int(m.sensor_adr[sensor])
        else:
            self._first_link = mujoco.mj_name2id(m, obj.mjOBJ_BODY, "rope_link1")
            ball = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, "rope_joint1")
            self._ball_qpos, self._ball_dof = int(m.jnt_qposadr[ball]), int(m.jnt_dofadr[ball])
        self._bad_qacc = int(mujoco.mjtWarning.mjWARN_BADQACC)
        self._velocity = np.zeros(6)

    @property
    def rope_length(self) -> float:
        """``L``, m."""
        return self._rope_length

    def set_rope_length(self, rope_length: float) -> None:
        """Change ``L``: the tendon's range in place (effective from the next step), or for
        the chain a rebuilt model, reset to the current vehicle state with the chain hanging."""
        _check_rope_length(self.rope, rope_length)
        if isinstance(self.rope, TendonRope):
            self.model.tendon_range[self._tendon] = (0.0, rope_length)
            self._rope_length = float(rope_length)
        else:
            state = self.observation
            self._build(rope_length)
            self.reset(state)

    def reset(self, state, payload_position=None) -> np.ndarray:
        """Put the vehicle in ``state``, the payload hanging ``L`` below the CoM.

        Args:
            state: ``[13]`` ``[x, y, z, qw, qx, qy, qz, vx, vy, vz, bx, by, bz]`` (module
                notes); the quaternion is normalised.
            payload_position: ``[3]`` world position, m; default ``L`` below the CoM with the
                rope just taut (1e-9 L longer, so the limit holds the weight from the start).
                The chain must start straight: the point must lie ``L`` from the CoM.
                The payload moves with the CoM's velocity (the chain does not turn).

        Returns:
            The observation ``[13]``.

        Raises:
            ValueError: for non-finite input, a quaternion whose norm is not 1 ± 1e-3, or a
                chain payload that is not ``L`` from the CoM.
        """
        state = _vector("state", state, 13)
        norm = np.linalg.norm(state[3:7])
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"state[3:7] must be a unit quaternion (qw, qx, qy, qz), its norm "
                             f"is {norm:.6g}")
        state[3:7] /= norm
        m, d, length = self.model, self.data, self._rope_length
        offset = (np.array([0.0, 0.0, -length * (1 + 1e-9)]) if payload_position is None
                  else _vector("payload_position", payload_position, 3) - state[0:3])
        mujoco.mj_resetData(m, d)
        d.qpos[self._qpos:self._qpos + 7] = state[0:7]
        d.qvel[self._dof:self._dof + 6] = state[7:13]
        d.ctrl[self._ctrl] = self._hover
        if isinstance(self.rope, TendonRope):
            d.qpos[self._payload_qpos:self._payload_qpos + 3] = state[0:3] + offset
            d.qvel[self._payload_dof:self._payload_dof + 3] = state[7:10]
        else:
            distance = float(np.linalg.norm(offset))
            if abs(distance - length) > 1e-3 * length:
                raise ValueError(f"payload_position must lie L = {length:g} m from the CoM for "
                                 f"the chain rope, it is {distance:.6g} m away")
            link, rel, rot = np.zeros(4), np.zeros(4), np.zeros(9)
            mujoco.mju_quatZ2Vec(link, -offset)  # the links hang along their -z axes
            mujoco.mju_negQuat(rel, state[3:7])
            mujoco.mju_mulQuat(rel, rel, link)  # the first link relative to the vehicle
            d.qpos[self._ball_qpos:self._ball_qpos + 4] = rel
            # Ball-joint velocities are relative to the parent, in the child's frame: the
            # straight chain does not turn in the world while the vehicle does.
            mujoco.mju_quat2Mat(rot, rel)
            d.qvel[self._ball_dof:self._ball_dof + 3] = -rot.reshape(3, 3).T @ state[10:13]
        mujoco.mj_forward(m, d)
        return self.observation

    def step(self, thrusts) -> np.ndarray:
        """Hold motor thrusts ``[4]`` (N, clamped to [0, 13] by MuJoCo) for one sample.

        Returns:
            The observation ``[13]`` at the end of the sample.

        Raises:
            ValueError: for thrusts that are not 4 finite numbers.
            RuntimeError: if MuJoCo flags the simulation as unstable.
        """
        self.data.ctrl[self._ctrl] = _vector("thrusts", thrusts, 4)
        self.advance()
        return self.observation

    def advance(self) -> None:
        """One sample under the thrusts in ``data.ctrl``, then ``mj_forward`` so that the
        rope force is the new state's (the data generator's path, without checks)."""
        m, d = self.model, self.data
        # One call per sample: MuJoCo loops over the substeps in C and releases the GIL.
        mujoco.mj_step(m, d, nstep=self.substeps)
        mujoco.mj_forward(m, d)
        if d.warning[self._bad_qacc].number:
            raise RuntimeError(f"the MuJoCo drone became unstable at t = {d.time:.4f} s "
                               f"(thrusts {d.ctrl[self._ctrl]} N); use a smaller timestep")

    @property
    def observation(self) -> np.ndarray:
        """``[13]`` ``[x, y, z, qw, qx, qy, qz, vx, vy, vz, bx, by, bz]`` (module notes)."""
        return np.concatenate([self.data.qpos[self._qpos:self._qpos + 7],
                               self.data.qvel[self._dof:self._dof + 6]])

    def read_hidden(self, out: np.ndarray) -> None:
        """Write what the observation hides into ``out [9]``: the payload's world position
        (m) and velocity (m/s) and the rope's world force on the vehicle (N).

        The force of the tendon is its limit force (:attr:`rope_tension`) along the unit
        vector to the payload. That of the chain is minus the force part of the first link's
        ``cfrc_int``, i.e. what the first link exerts on the vehicle; it counts the (small)
        fluid drag on the chain and the payload as carried by the rope, because MuJoCo keeps
        passive forces out of ``cfrc_ext``.
        """
        m, d = self.model, self.data
        if isinstance(self.rope, TendonRope):
            position = d.qpos[self._payload_qpos:self._payload_qpos + 3]
            out[0:3], out[3:6] = position, d.qvel[self._payload_dof:self._payload_dof + 3]
            tension = d.sensordata[self._tension]
            if tension > 0.0:
                offset = position - d.qpos[self._qpos:self._qpos + 3]
                out[6:9] = offset * (tension / math.sqrt(offset @ offset))
            else:
                out[6:9] = 0.0
        else:
            out[0:3] = d.xpos[self._payload]
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, self._payload,
                                     self._velocity, 0)
            out[3:6] = self._velocity[3:6]
            mujoco.mj_rnePostConstraint(m, d)
            out[6:9] = -d.cfrc_int[self._first_link, 3:6]

    def _hidden(self) -> np.ndarray:
        out = np.empty(9)
        self.read_hidden(out)
        return out

    @property
    def payload_position(self) -> np.ndarray:
        """``[3]`` world position of the payload, m."""
        return self._hidden()[0:3]

    @property
    def payload_velocity(self) -> np.ndarray:
        """``[3]`` world velocity of the payload, m/s."""
        return self._hidden()[3:6]

    @property
    def rope_force(self) -> np.ndarray:
        """``[3]`` world force of the rope on the vehicle (at its CoM), N; 0 when slack
        (:meth:`read_hidden` says how it is computed)."""
        return self._hidden()[6:9]

    @property
    def rope_tension(self) -> float:
        """Magnitude of the rope force, N: the tendon's limit force (sensor
        ``tendonlimitfrc``, the constraint force of the tendon's limit row in ``efc_force``),
        or ``|rope_force|`` of the chain."""
        if isinstance(self.rope, ChainRope):
            return float(np.linalg.norm(self.rope_force))
        return float(self.data.sensordata[self._tension])

    @property
    def rope_stretch(self) -> float:
        """Distance from the CoM to the payload minus ``L``, m (> 0: stretched)."""
        offset = self.payload_position - self.data.qpos[self._qpos:self._qpos + 3]
        return float(np.linalg.norm(offset)) - self._rope_length

    @property
    def time(self) -> float:
        """Simulated time since the last reset, s."""
        return float(self.data.time)


class DronePlant(Plant):
    """The simulator as a closed-loop plant: 1e-4 s physics by default (reference §4.7).

    ``reset(initial)`` takes the 13-state (payload hanging at rest), ``step`` the thrusts;
    :meth:`hidden` is what an oracle may read.
    """

    def __init__(self, rope_length: float = 1.0, rope: str | TendonRope | ChainRope = "tendon",
                 *, timestep: float = 1e-4, sample_time: float = 0.01,
                 payload_mass: float = PAYLOAD_MASS) -> None:
        self.simulator = DroneSimulator(rope_length, rope, timestep=timestep,
                                        sample_time=sample_time, payload_mass=payload_mass)

    def reset(self, initial):
        return self.simulator.reset(initial)

    def step(self, control):
        return self.simulator.step(control)

    def hidden(self) -> dict[str, float]:
        """The rope force on the vehicle (N, world), its tension and the payload position (m)."""
        force, position = self.simulator.rope_force, self.simulator.payload_position
        return {"rope_fx": float(force[0]), "rope_fy": float(force[1]),
                "rope_fz": float(force[2]), "rope_tension": float(np.linalg.norm(force)),
                "payload_x": float(position[0]), "payload_y": float(position[1]),
                "payload_z": float(position[2])}
