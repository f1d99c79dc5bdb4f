"""Quadrotor with a rope-suspended payload: the MuJoCo simulator of the drone experiments.

:class:`DroneSimulator` steps the scene of :mod:`hypermpc.systems.drone._scene` (the authors'
scene, with the departures listed there) one sample at a time; :class:`DronePlant` is the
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
from hypermpc.systems._physics import substeps as _substeps
from hypermpc.systems.drone._scene import (
    ALLOCATION,
    CHAIN,
    COM_HEIGHT,
    GRAVITY,
    MAX_THRUST,
    PAYLOAD_MASS,
    PITCH_ARM,
    ROLL_ARM,
    ROPE_SOLIMP,
    ROPE_SOLREF,
    STATE_NAMES,
    TENDON,
    VEHICLE_INERTIA,
    VEHICLE_MASS,
    YAW_COEFFICIENT,
    Rope,
    _check_rope_length,
    as_rope,
    build_drone_xml,
    rope_nodes,
)

__all__ = [
    "GRAVITY", "VEHICLE_MASS", "PAYLOAD_MASS", "ROLL_ARM", "PITCH_ARM", "YAW_COEFFICIENT",
    "MAX_THRUST", "COM_HEIGHT", "VEHICLE_INERTIA", "ALLOCATION", "ROPE_SOLREF", "ROPE_SOLIMP",
    "STATE_NAMES", "Rope", "TENDON", "CHAIN", "as_rope", "build_drone_xml", "DroneSimulator",
    "DronePlant",
]


def _vector(name: str, value, size: int) -> np.ndarray:
    out = np.array(value, dtype=float)  # a copy: reset() normalises the quaternion in place
    if out.shape != (size,) or not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
    return out


class DroneSimulator:
    """The quadrotor and its payload, stepped at the sample time with thrusts held within it.

    Args:
        rope_length: ``L``, m (>= 1e-3; 0.01 gives a payload that moves with the vehicle).
        rope: ``"tendon"`` (the paper's massless rope), ``"chain"`` or a :class:`Rope`.
        timestep: physics step, s (1e-3 for the datasets, 1e-4 for MPC evaluation, as in
            the authors' code).
        sample_time: control/observation period, s (an integer multiple of ``timestep``).
        payload_mass: kg.

    The rope force, tension and payload are read at the current state under the thrusts of
    the sample just ended (after :meth:`reset`: the hover thrusts ``g · total mass / 4``).
    After construction the vehicle hovers at rest at ``(0, 0, 2)`` with the payload hanging.
    """

    def __init__(self, rope_length: float = 1.0, rope: str | Rope = "tendon", *,
                 timestep: float = 1e-3, sample_time: float = 0.01,
                 payload_mass: float = PAYLOAD_MASS) -> None:
        self.rope = as_rope(rope)
        self.timestep, self.sample_time, self.payload_mass = timestep, sample_time, payload_mass
        self.substeps = _substeps(sample_time, timestep)
        m = self.model = mujoco.MjModel.from_xml_string(
            build_drone_xml(rope_length, self.rope, timestep, payload_mass))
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
        # (qpos, dof) addresses of the x slide of each point mass, vehicle side first; its
        # y and z slides follow (build_drone_xml)
        slides = [mujoco.mj_name2id(m, obj.mjOBJ_JOINT, f"{n}_x") for n in rope_nodes(self.rope)]
        self._nodes = [(int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])) for j in slides]
        self._payload_qpos, self._payload_dof = self._nodes[-1]
        self._segments = [mujoco.mj_name2id(m, obj.mjOBJ_TENDON, f"rope{k}")
                          for k in range(1, self.rope.segments + 1)]
        self._tension = int(m.sensor_adr[mujoco.mj_name2id(m, obj.mjOBJ_SENSOR, "rope_tension")])
        # MuJoCo resets the state when it meets a non-finite or huge qpos, qvel or qacc (to
        # the hover at 2 m of the MJCF, which looks plausible): any of them is an error.
        warning = mujoco.mjtWarning
        self._unstable = [int(w) for w in (warning.mjWARN_BADQPOS, warning.mjWARN_BADQVEL,
                                           warning.mjWARN_BADQACC)]
        self.reset([0.0, 0.0, 2.0, 1.0] + [0.0] * 9)

    @property
    def rope_length(self) -> float:
        """``L``, m."""
        return self._rope_length

    def set_rope_length(self, rope_length: float) -> None:
        """Change ``L`` in place (``model.tendon_range``, no rebuild), from the next step.

        A rope shorter than the current distance to the payload pulls it in hard: reset
        after shortening it by more than a few per cent.
        """
        _check_rope_length(rope_length)
        self.model.tendon_range[self._segments] = (0.0, rope_length / self.rope.segments)
        self._rope_length = float(rope_length)

    def reset(self, state, payload_position=None) -> np.ndarray:
        """Put the vehicle in ``state`` and the payload ``L`` below the CoM.

        Args:
            state: ``[13]`` ``[x, y, z, qw, qx, qy, qz, vx, vy, vz, bx, by, bz]`` (module
                notes); the quaternion is normalised.
            payload_position: ``[3]`` world position, m; default ``L`` below the CoM with the
                rope just taut (1e-9 L longer, so its limit holds the weight from the start).
                The chain's beads start evenly spaced on the straight line to it. The
                payload and the beads move with the CoM's velocity.

        Returns:
            The observation ``[13]``.

        Raises:
            ValueError: for non-finite input or a quaternion whose norm is not 1 ± 1e-3.
        """
        state = _vector("state", state, 13)
        norm = np.linalg.norm(state[3:7])
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"state[3:7] must be a unit quaternion (qw, qx, qy, qz), its norm "
                             f"is {norm:.6g}")
        state[3:7] /= norm
        m, d = self.model, self.data
        offset = (np.array([0.0, 0.0, -self._rope_length * (1 + 1e-9)])
                  if payload_position is None
                  else _vector("payload_position", payload_position, 3) - state[0:3])
        mujoco.mj_resetData(m, d)
        d.qpos[self._qpos:self._qpos + 7] = state[0:7]
        d.qvel[self._dof:self._dof + 6] = state[7:13]
        d.ctrl[self._ctrl] = self._hover
        for k, (qpos, dof) in enumerate(self._nodes, start=1):
            d.qpos[qpos:qpos + 3] = state[0:3] + offset * (k / len(self._nodes))
            d.qvel[dof:dof + 3] = state[7:10]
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
        start = d.time
        # One call per sample: MuJoCo loops over the substeps in C and releases the GIL.
        mujoco.mj_step(m, d, nstep=self.substeps)
        mujoco.mj_forward(m, d)
        # mj_step checks its input state; check the last substep's result now (cheap loops)
        mujoco.mj_checkPos(m, d)
        mujoco.mj_checkVel(m, d)
        mujoco.mj_checkAcc(m, d)
        if any(d.warning[w].number for w in self._unstable):
            raise RuntimeError(f"the MuJoCo drone became unstable in the sample from t = "
                               f"{start:.4f} s (MuJoCo has reset it); use a smaller timestep")

    @property
    def observation(self) -> np.ndarray:
        """``[13]`` ``[x, y, z, qw, qx, qy, qz, vx, vy, vz, bx, by, bz]`` (module notes)."""
        return np.concatenate([self.data.qpos[self._qpos:self._qpos + 7],
                               self.data.qvel[self._dof:self._dof + 6]])

    def read_hidden(self, out: np.ndarray) -> None:
        """Write what the observation hides into ``out [9]``: the payload's world position
        (m) and velocity (m/s) and the rope's world force on the vehicle (N): the limit
        force of the first segment (:attr:`rope_tension`) along the unit vector from the CoM
        to that segment's far end (the payload, or the chain's first bead)."""
        d = self.data
        out[0:3] = d.qpos[self._payload_qpos:self._payload_qpos + 3]
        out[3:6] = d.qvel[self._payload_dof:self._payload_dof + 3]
        tension = d.sensordata[self._tension]
        if tension > 0.0:
            first = self._nodes[0][0]
            offset = d.qpos[first:first + 3] - d.qpos[self._qpos:self._qpos + 3]
            out[6:9] = offset * (tension / math.sqrt(offset @ offset))
        else:
            out[6:9] = 0.0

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
        """Tension of the rope at the vehicle, N: the first segment's tendon-limit force (the
        sensor ``tendonlimitfrc``, i.e. that limit's row of ``efc_force``); 0 when slack."""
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
    """The simulator as a closed-loop plant: 1e-4 s physics by default (the authors' MPC runs).

    ``reset(initial)`` takes the 13-state (payload hanging at rest), ``step`` the thrusts;
    :meth:`hidden` is what an oracle may read.
    """

    def __init__(self, rope_length: float = 1.0, rope: str | Rope = "tendon", *,
                 timestep: float = 1e-4, sample_time: float = 0.01,
                 payload_mass: float = PAYLOAD_MASS) -> None:
        self.simulator = DroneSimulator(rope_length, rope, timestep=timestep,
                                        sample_time=sample_time, payload_mass=payload_mass)

    def reset(self, initial):
        return self.simulator.reset(initial)

    def step(self, control):
        return self.simulator.step(control)

    def hidden(self) -> dict[str, float]:
        """The rope force on the vehicle (N, world), its tension and the payload position (m)."""
        hidden = self.simulator._hidden()
        position, force = hidden[0:3], hidden[6:9]
        return {"rope_fx": float(force[0]), "rope_fy": float(force[1]),
                "rope_fz": float(force[2]), "rope_tension": float(np.linalg.norm(force)),
                "payload_x": float(position[0]), "payload_y": float(position[1]),
                "payload_z": float(position[2])}
