"""MuJoCo pendulum with gear backlash: the simulator behind the pendulum experiments.

The model follows the authors' ``pendulum_backlash_sim_mujoco.py``: a motor-side "gear"
body turned by the motor joint, and a child body carrying the link, attached to the gear by
a hinge whose joint limit of ±``backlash_deg`` is the free play of the gears (MuJoCo's
suggested way to model backlash). The observation is the absolute link angle and velocity,
``q = q_motor + q_backlash`` (0 = hanging down, π = upright).

Deliberate departures from the authors' simulator:

- The gear decoration (hub and 20 red spheres) is visual only. In the reference it has the
  default density and gives the motor side ≈ 0.053 kg m² of inertia with an off-axis
  centre of mass, i.e. a gravity torque on the gear. Here the motor side has that inertia
  as an on-axis rotor, :data:`MOTOR_INERTIA` (see its docstring), and no gravity torque.
- The link diameter is 0.02 m (the paper's value; the reference code used 0.02 as radius).
- The joint limit is stiffer than MuJoCo's default (:data:`BACKLASH_SOLREF`,
  :data:`BACKLASH_SOLIMP`), so the link does not pass the ±15° stop noticeably (the
  reference's soft limit let it reach ≈ 18°).
- The dataset's initial velocity is ``dq0 ~ U(-10, 10)`` instead of the constant 10 rad/s
  of the authors' degenerate range (the paper does not state it).

The datasets are generated in :mod:`hypermpc.systems.pendulum.data`.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from hypermpc.errors import ConfigError
from hypermpc.mpc.closed_loop import Plant
from hypermpc.systems._physics import check_positive as _check_positive
from hypermpc.systems._physics import substeps as _substeps

__all__ = [
    "build_pendulum_xml",
    "PendulumSimulator",
    "PendulumPlant",
    "MOTOR_INERTIA",
    "MOTOR_MASS",
    "BACKLASH_SOLREF",
    "BACKLASH_SOLIMP",
    "CONTACT_FRACTION",
    "DQ0_MAX",
]

MOTOR_INERTIA = 0.053
"""Rotor inertia of the motor side (motor + gear) about the hinge, kg m².

The gear *decoration* is massless (visual only), but a geared motor is not: its rotor and gear
inertia is what makes the free play last. A massless motor side would cross the 30° of
play in 2–3 samples (the motor spins up at ``τ / I_m``), so backlash would barely show at
100 Hz. The default is the motor-side inertia the reference's simulator effectively had
(≈ 0.053 kg m², from its gear geoms' default density), placed on the axis,
i.e. without that model's accidental off-axis centre of mass and its gravity torque. Pass
``motor_inertia`` to study other values; it must be large enough for explicit RK4
(``b·dt / I_m < 2.5``)."""

MOTOR_MASS = 1e-6
"""Mass of the motor side, kg; at the axis, so it adds no gravity torque (MuJoCo needs > 0)."""

BACKLASH_SOLREF = (0.002, 1.0)
"""``solreflimit`` of the backlash stop: time constant 2 ms (20 steps of 1e-4 s), critical damping.

MuJoCo's default (0.02 s) lets the gears pass the stop by a few degrees when they meet at
speed (the reference's data reach ≈ 18° for the ±15° play); 2 ms keeps the overshoot
within a few %, so the play is the paper's 30° (±15°)."""

BACKLASH_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
"""``solimplimit`` of the backlash stop: impedance close to 1 so that a sustained torque
presses the gears only ≈ 1e-4 rad past the stop (the steady-state penetration scales with
``1 - d`` times the motor side's unconstrained acceleration ``τ / I_m``)."""

CONTACT_FRACTION = 0.98
"""The gears are "in contact" when ``|q_backlash| > 0.98 · limit`` (the authors' test)."""

DQ0_MAX = 10.0
"""Dataset initial velocity range ``dq0 ~ U(-DQ0_MAX, DQ0_MAX)``, rad/s (module docstring)."""

_RK4_STABILITY_MARGIN = 2.5
"""Largest accepted ``b·dt / I_m``; RK4's stability limit on the real axis is 2.785."""

_GEAR_RADIUS = 0.2
_N_GEAR_SPHERES = 20


def _gear_spheres(backlash_deg: float | None) -> str:
    # As in the authors' simulator: spheres at angles linspace(β + 0.2, 2π - β - 0.2, 20)
    # rotated by -π/2, which leaves a gap around the bottom where the link hangs. Visual
    # only (massless).
    beta = math.radians(backlash_deg or 0.0)
    angles = np.linspace(beta + 0.2, 2 * math.pi - beta - 0.2, _N_GEAR_SPHERES) - math.pi / 2
    return "\n".join(
        f'      <geom name="gear_tooth_{i}" type="sphere" size="0.025" '
        f'pos="{_GEAR_RADIUS * math.cos(a):.9f} 0 {_GEAR_RADIUS * math.sin(a):.9f}" '
        f'rgba="1 0 0 1" mass="0" contype="0" conaffinity="0" group="1"/>'
        for i, a in enumerate(angles)
    )



def build_pendulum_xml(backlash_deg: float | None = 15.0, timestep: float = 1e-4,
                       mass: float = 1.0, length: float = 0.5, diameter: float = 0.02,
                       damping: float = 0.05, frictionloss: float = 0.0,
                       motor_inertia: float = MOTOR_INERTIA) -> str:
    """MJCF text of the pendulum with backlash (the authors' model, module notes).

    Args:
        backlash_deg: free play on each side of the link, degrees (the joint range is
            ``±backlash_deg``, i.e. twice that in total); ``None`` attaches the link
            rigidly to the motor (no backlash joint).
        timestep: physics step of the RK4 integrator, s (1e-4 default, 1e-5 also works).
        mass: link mass ``m``, kg.
        length: link length ``l``, m (a cylinder from the axis straight down at q = 0).
        diameter: link diameter, m.
        damping: viscous friction ``b`` of the motor joint, N m s/rad.
        frictionloss: dry friction ``f`` of the motor joint, N m.
        motor_inertia: rotor inertia of the motor side about the hinge, kg m² (also
            present without backlash, where motor and link turn together).

    Returns:
        The MJCF XML string, with joints ``motor`` (and ``backlash``) and actuator ``motor``.

    Raises:
        ConfigError: for a non-positive size, mass or step, or when ``damping·timestep`` is
            too large for RK4 on the motor's rotor inertia (reduce the timestep).
    """
    _check_positive("timestep", timestep)
    _check_positive("mass", mass)
    _check_positive("length", length)
    _check_positive("diameter", diameter)
    _check_positive("damping", damping, allow_zero=True)
    _check_positive("frictionloss", frictionloss, allow_zero=True)
    _check_positive("motor_inertia", motor_inertia)
    if backlash_deg is not None:
        _check_positive("backlash_deg", backlash_deg)
        if backlash_deg >= 180.0:
            raise ConfigError(f"backlash_deg must be < 180 degrees, got {backlash_deg!r}")
        if damping * timestep / motor_inertia > _RK4_STABILITY_MARGIN:
            raise ConfigError(
                f"timestep {timestep:g} s is too long for damping {damping:g} N m s/rad: "
                f"the motor side's time constant I_m/b = {motor_inertia / damping:.3g} s "
                f"makes RK4 unstable; use timestep <= "
                f"{_RK4_STABILITY_MARGIN * motor_inertia / damping:.3g} s or a larger "
                "motor_inertia")

    link_geom = (
        f'<geom name="link" type="cylinder" fromto="0 0 0 0 0 {-length!r}" '
        f'size="{diameter / 2!r}" mass="{mass!r}" rgba="0 1 0 1" contype="0" conaffinity="0"/>')
    motor_inertial = (f'<inertial pos="0 0 0" mass="{MOTOR_MASS!r}" diaginertia='
                      f'"{motor_inertia!r} {motor_inertia!r} {motor_inertia!r}"/>')
    if backlash_deg is None:
        # Without backlash the link is welded to the motor body: the same system with the
        # gap closed.
        link_body = f'<body name="link_body">\n        {link_geom}\n      </body>'
    else:
        solref = " ".join(repr(v) for v in BACKLASH_SOLREF)
        solimp = " ".join(repr(v) for v in BACKLASH_SOLIMP)
        link_body = (
            '<body name="link_body">\n'
            f'        <joint name="backlash" limited="true" '
            f'range="{-backlash_deg!r} {backlash_deg!r}" armature="0" damping="0" '
            f'solreflimit="{solref}" solimplimit="{solimp}"/>\n'
            f'        {link_geom}\n'
            '      </body>')

    # Collision detection is off: nothing can touch (all geoms have contype 0); the backlash
    # stop is a joint limit, which the "contact" flag does not affect.
    return f"""<mujoco model="pendulum_backlash">
  <compiler angle="degree" inertiafromgeom="auto"/>
  <option timestep="{timestep!r}" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 -1 0"/>
  </default>
  <worldbody>
    <light pos="0 -2 2" dir="0 1 -1"/>
    <camera name="fixed" pos="0 -2 0.2" xyaxes="1 0 0 0 0 1"/>
    <body name="gear" pos="0 0 0.2">
      {motor_inertial}
      <joint name="motor" damping="{damping!r}" armature="0" frictionloss="{frictionloss!r}"/>
      <geom name="hub" type="cylinder" fromto="0 -0.03 0 0 0.03 0" size="0.04"
            rgba="0.5 0.5 0.5 1" mass="0" contype="0" conaffinity="0" group="1"/>
{_gear_spheres(backlash_deg)}
      {link_body}
    </body>
  </worldbody>
  <actuator>
    <motor name="motor" joint="motor" gear="1"/>
  </actuator>
</mujoco>
"""




class PendulumSimulator:
    """Pendulum with backlash stepped at the sample time, torque held within each sample.

    Args:
        backlash_deg: free play on each side, degrees; ``None`` for no backlash.
        timestep: physics step, s.
        sample_time: control/observation period, s (an integer multiple of ``timestep``).
        **physics: further keyword arguments of :func:`build_pendulum_xml` (``mass``,
            ``length``, ``diameter``, ``damping``, ``frictionloss``, ``motor_inertia``).
    """

    def __init__(self, backlash_deg: float | None = 15.0, timestep: float = 1e-4,
                 sample_time: float = 0.01, **physics: float) -> None:
        self.backlash_deg = backlash_deg
        self.sample_time = sample_time
        self.substeps = _substeps(sample_time, timestep)
        self.model = mujoco.MjModel.from_xml_string(
            build_pendulum_xml(backlash_deg, timestep, **physics))
        self.data = mujoco.MjData(self.model)
        m = self.model
        motor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "motor")
        self._motor_qpos = int(m.jnt_qposadr[motor])
        self._motor_dof = int(m.jnt_dofadr[motor])
        self._actuator = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "motor")
        if backlash_deg is None:
            self._backlash_qpos = self._backlash_dof = None
            self.backlash_limit = 0.0
        else:
            bl = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "backlash")
            self._backlash_qpos = int(m.jnt_qposadr[bl])
            self._backlash_dof = int(m.jnt_dofadr[bl])
            self.backlash_limit = float(m.jnt_range[bl, 1])  # rad after compilation
        self._bad_qacc = int(mujoco.mjtWarning.mjWARN_BADQACC)
        self.reset(0.0, 0.0)

    def reset(self, q: float, dq: float) -> np.ndarray:
        """Put the motor at angle ``q`` (rad) and velocity ``dq`` (rad/s), gears centred.

        The backlash joint and the torque are set to 0 (as the authors' ``set_state``), so
        the link starts at the motor angle in the middle of the free play.

        Returns:
            The observation ``[q, dq]``, shape ``[2]``.
        """
        if not (math.isfinite(q) and math.isfinite(dq)):
            raise ValueError(f"initial state must be finite, got q={q!r}, dq={dq!r}")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._motor_qpos] = q
        self.data.qvel[self._motor_dof] = dq
        mujoco.mj_forward(self.model, self.data)
        return self.observation

    def step(self, tau: float) -> np.ndarray:
        """Apply motor torque ``tau`` (N m) for one sample time and return ``[q, dq]``.

        Raises:
            ValueError: for a non-finite torque.
            RuntimeError: if MuJoCo flags the simulation as unstable (it would otherwise
                silently reset the state).
        """
        if not math.isfinite(tau):
            raise ValueError(f"torque must be finite, got {tau!r}")
        self.data.ctrl[self._actuator] = tau
        # One call per sample: MuJoCo loops over the substeps in C and releases the GIL.
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)
        if self.data.warning[self._bad_qacc].number:
            raise RuntimeError(
                f"MuJoCo pendulum became unstable at t = {self.data.time:.4f} s "
                f"(torque {tau!r} N m); use a smaller timestep")
        return self.observation

    @property
    def observation(self) -> np.ndarray:
        """Absolute link angle and velocity ``[q, dq]`` (rad, rad/s), shape ``[2]``."""
        return np.array([self.data.qpos[self._motor_qpos] + self.backlash_angle,
                         self.data.qvel[self._motor_dof] + self.backlash_velocity])

    @property
    def backlash_angle(self) -> float:
        """Link angle relative to the motor, rad (0 without backlash)."""
        if self._backlash_qpos is None:
            return 0.0
        return float(self.data.qpos[self._backlash_qpos])

    @property
    def backlash_velocity(self) -> float:
        """Link velocity relative to the motor, rad/s (0 without backlash)."""
        if self._backlash_dof is None:
            return 0.0
        return float(self.data.qvel[self._backlash_dof])

    @property
    def in_contact(self) -> bool:
        """Whether the gears touch (|q_backlash| > 0.98·limit); always True without backlash."""
        if self._backlash_qpos is None:
            return True
        return abs(self.backlash_angle) > CONTACT_FRACTION * self.backlash_limit

    @property
    def time(self) -> float:
        """Simulated time since the last reset, s."""
        return float(self.data.time)


class PendulumPlant(Plant):
    """The simulator as a closed-loop plant; an oracle may read whether the gears touch."""

    def __init__(self, backlash_deg: float | None = 15.0, **kwargs):
        self.simulator = PendulumSimulator(backlash_deg, **kwargs)

    def reset(self, initial):
        return self.simulator.reset(float(initial[0]), float(initial[1]))

    def step(self, control):
        return self.simulator.step(float(control[0]))

    def hidden(self) -> dict[str, float]:
        return {"contact": float(self.simulator.in_contact)}
