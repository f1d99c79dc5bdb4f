"""The MuJoCo scene of the quadrotor with a rope-suspended payload: geometry, ropes, MJCF.

The scene follows the authors' ``drone_sim.py`` (built on the Menagerie Skydio X2, the paper's
appendix C.1), from
primitive geoms only: four rotor ellipsoids of 0.25 kg and a fuselage ellipsoid of 0.325 kg
(1.325 kg in all), four thrust motors at the rotors, a floor at z = 0, and a 0.5 kg point
mass on a massless, length-limited spatial tendon (the paper's "rope attached at the centre
of mass", appendix C.1). Fluid drag is on (air density and viscosity), as in the authors'
scene.

State, as recorded and observed (13 numbers, the analytic model's convention):
``[x, y, z, qw, qx, qy, qz, vx, vy, vz, bx, by, bz]`` = the vehicle's centre of mass in the
world (m), its unit quaternion w-x-y-z (body → world), its world-frame velocity (m/s) and
its body-frame angular velocity (rad/s): the free joint's ``qpos[0:7]``, ``qvel[0:6]``.

Deliberate departures from the reference scene (for docs/drone.md):

- The body origin is the vehicle's centre of mass (the geoms are shifted down by
  :data:`COM_HEIGHT`), so the free joint's position is the CoM and the rope is attached
  there (the reference attached it at the origin, ≈ 5 cm below the CoM).
- All rotors sit at one height (the mean of the reference's 0.05 m and 0.08 m), so the
  principal axes of inertia are the body axes (:data:`VEHICLE_INERTIA`, diagonal).
- The yaw moment is :data:`YAW_COEFFICIENT` = 0.0201 N m per N of thrust (the Menagerie X2;
  the reference scene has 0.201, ten times a propeller's drag-to-thrust ratio).
- The rope's limit is stiffer than MuJoCo's default (:data:`ROPE_SOLREF`), so it stretches
  by < 1 % in the datasets (far more with the default; ``docs/drone.md``); the payload
  starts hanging, not stretched by 0.2 m.
- A second rope, :data:`CHAIN` (beyond the paper): a lumped-mass rope (:class:`Rope`).

The simulator is :mod:`hypermpc.systems.drone.sim` (which re-exports the public names here).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from hypermpc.errors import ConfigError
from hypermpc.systems._physics import check_positive as _check_positive

__all__ = [
    "GRAVITY", "VEHICLE_MASS", "PAYLOAD_MASS", "ROLL_ARM", "PITCH_ARM", "YAW_COEFFICIENT",
    "MAX_THRUST", "COM_HEIGHT", "VEHICLE_INERTIA", "ALLOCATION", "ROPE_SOLREF", "ROPE_SOLIMP",
    "STATE_NAMES", "Rope", "TENDON", "CHAIN", "as_rope", "rope_nodes", "build_drone_xml",
]

GRAVITY = 9.81
"""Gravitational acceleration of the simulator, m/s² (MuJoCo's default, which the
reference's scene and PID use; its analytic model's ``g0 = 9.80665`` differs by 0.04 %)."""

VEHICLE_MASS = 1.325
"""Mass of the vehicle, kg (the paper, Sec. 4.3): 4 rotors of 0.25 + fuselage 0.325, as in the
authors' scene."""

PAYLOAD_MASS = 0.5
"""Default payload mass, kg (the paper's main setting)."""

ROLL_ARM = 0.18
"""Lateral distance of each rotor from the roll axis, m: ``Mx = 0.18 (-u1 + u2 + u3 - u4)``."""

PITCH_ARM = 0.14
"""Longitudinal distance of each rotor from the pitch axis, m: ``My = 0.14 (u1 + u2 - u3 - u4)``."""

YAW_COEFFICIENT = 0.0201
"""Yaw moment per newton of thrust, N m/N: ``Mz = c (u1 - u2 + u3 - u4)`` (Menagerie X2)."""

MAX_THRUST = 13.0
"""Upper end of each motor's ``ctrlrange`` [0, 13], N (the authors' scene)."""

_ROTOR_XY = ((-PITCH_ARM, -ROLL_ARM), (-PITCH_ARM, ROLL_ARM), (PITCH_ARM, ROLL_ARM),
             (PITCH_ARM, -ROLL_ARM))
_YAW_SIGNS = (1.0, -1.0, 1.0, -1.0)
_ROTOR_SIZE, _ROTOR_MASS = (0.13, 0.13, 0.01), 0.25
_FUSELAGE_SIZE, _FUSELAGE_MASS = (0.16, 0.04, 0.02), 0.325
_ROTOR_HEIGHT = 0.065  # mean of the reference's 0.05 (rotors 1, 2) and 0.08 (rotors 3, 4)
_FUSELAGE_HEIGHT = 0.02
_PAYLOAD_RADIUS = 0.025

COM_HEIGHT = (4 * _ROTOR_MASS * _ROTOR_HEIGHT + _FUSELAGE_MASS * _FUSELAGE_HEIGHT) / VEHICLE_MASS
"""Height of the CoM above the reference's body origin, m (≈ 0.054); the geoms are shifted
down by it so that the body origin is the CoM (the reference's rotor heights give the same)."""


def _vehicle_inertia() -> tuple[float, float, float]:
    # Solid ellipsoids about their centres, I_xx = m (b² + c²) / 5, moved to the CoM
    # (parallel axes); the products vanish because the rotors sit symmetrically at one height.
    parts = [(_ROTOR_MASS, _ROTOR_SIZE, (x, y, _ROTOR_HEIGHT - COM_HEIGHT)) for x, y in _ROTOR_XY]
    parts.append((_FUSELAGE_MASS, _FUSELAGE_SIZE, (0.0, 0.0, _FUSELAGE_HEIGHT - COM_HEIGHT)))
    inertia = np.zeros(3)
    for mass, (a, b, c), r in parts:
        inertia += mass * np.array([b * b + c * c, a * a + c * c, a * a + b * b]) / 5
        inertia += mass * (np.dot(r, r) - np.square(r))
    return tuple(float(v) for v in inertia)


VEHICLE_INERTIA = _vehicle_inertia()
"""Principal moments of inertia ``(Jx, Jy, Jz)`` about the CoM in body axes, kg m²
(≈ 0.0364, 0.0252, 0.0605); the MJCF states them in ``<inertial>`` so ``body_iquat`` is 1."""

ALLOCATION = np.array([[1.0, 1.0, 1.0, 1.0],
                       [-ROLL_ARM, ROLL_ARM, ROLL_ARM, -ROLL_ARM],
                       [PITCH_ARM, PITCH_ARM, -PITCH_ARM, -PITCH_ARM],
                       [YAW_COEFFICIENT * s for s in _YAW_SIGNS]])
"""``[4, 4]`` map from thrusts ``u`` (N) to ``[T, Mx, My, Mz]`` (N, N m, body frame)."""
ALLOCATION.setflags(write=False)

ROPE_SOLREF = (0.002, 1.0)
"""``solreflimit`` of the rope: time constant 2 ms (MuJoCo's floor of 2 physics steps at 1e-3
s), critical damping. The rope stretches most when it snaps taut; the stiffest limit MuJoCo
allows keeps that under 1 % of L in the datasets, where MuJoCo's default 20 ms lets it
stretch several times more (the measurements: ``docs/drone.md``)."""

ROPE_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
"""``solimplimit`` of the tendon rope: impedance close to 1, so a steady pull stretches it by
only ≈ 1e-5 m per g of the payload."""

STATE_NAMES = ("x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "bx", "by", "bz")
"""Names of the 13 state entries, in order (the dataset's state columns)."""

_MIN_ROPE_LENGTH = 1e-3



@dataclass(frozen=True)
class Rope:
    """A rope of ``segments`` massless, length-limited spatial tendons in series, ``L`` long.

    One segment (:data:`TENDON`) is the paper's rope: the payload on a massless tendon from
    the CoM, taut at ``L`` and slack when shorter. More segments (:data:`CHAIN`, beyond the
    paper) are joined at point masses ("beads", ``mass_fraction`` × the payload's mass in
    all): a lumped-mass rope that has mass, sags and whips. A chain of capsules on ball
    joints, the usual reduced-coordinate rope, went unstable under RK4 at 1e-3 s when the
    light chain snapped taut (5 of 12 flights with 6 links of 4 g; still 2 of 18 with 4
    links), because a straight chain is a singular configuration of its joint angles;
    tendon segments are soft constraints that MuJoCo solves implicitly. MuJoCo's cable
    plugin and ``<composite>`` are not in the current wheel. Changing ``L`` never rebuilds
    the model.

    Attributes:
        segments: number of tendon segments, each ``L / segments`` long.
        mass_fraction: the beads' total mass as a fraction of the payload's; 0 for one
            segment, > 0 for more.
        solref, solimp: ``solreflimit`` and ``solimplimit`` of every segment.
    """

    segments: int = 1
    mass_fraction: float = 0.0
    solref: tuple[float, float] = ROPE_SOLREF
    solimp: tuple[float, float, float, float, float] = ROPE_SOLIMP

    def __post_init__(self) -> None:
        if (isinstance(self.segments, bool) or not isinstance(self.segments, numbers.Integral)
                or self.segments < 1):
            raise ConfigError(f"Rope.segments must be an integer >= 1, got {self.segments!r}")
        _check_positive("Rope.mass_fraction", self.mass_fraction, allow_zero=True)
        if (self.segments > 1) != (self.mass_fraction > 0):
            raise ConfigError(f"a Rope of {self.segments} segment(s) needs mass_fraction "
                              f"{'> 0 (its beads need mass)' if self.segments > 1 else '0'}, "
                              f"got {self.mass_fraction!r}")


TENDON = Rope()
"""The paper's rope: one massless tendon (``rope="tendon"``)."""

CHAIN = Rope(segments=4, mass_fraction=0.05)
"""A rope with mass (``rope="chain"``): 4 segments joined at 3 beads of 8.3 g (5 % of the
0.5 kg payload). Each segment's limit yields like the tendon's, so the stretches add up
when the chain snaps taut; more segments stretch more, which is why there are only 4
(``docs/drone.md``)."""

_ROPES = {"tendon": TENDON, "chain": CHAIN}


def as_rope(rope: str | Rope) -> Rope:
    """The :class:`Rope` named ``"tendon"`` or ``"chain"``, or ``rope`` itself."""
    if isinstance(rope, Rope):
        return rope
    if isinstance(rope, str) and rope in _ROPES:
        return _ROPES[rope]
    raise ConfigError(f"rope must be 'tendon', 'chain' or a Rope, got {rope!r}")


def _check_rope_length(length: float) -> None:
    _check_positive("rope_length", length)
    if length < _MIN_ROPE_LENGTH:
        raise ConfigError(f"rope_length must be >= {_MIN_ROPE_LENGTH} m, got {length!r} (use "
                          "0.01 m for a payload that moves with the vehicle)")


def rope_nodes(rope: Rope) -> list[str]:
    """Bodies along the rope from the vehicle: ``bead1 … bead{n-1}``, then ``payload``."""
    return [f"bead{k}" for k in range(1, rope.segments)] + ["payload"]


def _point_mass(name: str, radius: float, mass: float, rgba: str) -> str:
    joints = "".join(f'<joint name="{name}_{a}" type="slide" axis="{axis}"/>'
                     for a, axis in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")))
    return (f'    <body name="{name}">{joints}<geom type="sphere" size="{radius}" '
            f'mass="{mass!r}" contype="0" conaffinity="0" rgba="{rgba}"/>'
            f'<site name="{name}"/></body>')


def build_drone_xml(rope_length: float = 1.0, rope: str | Rope = "tendon",
                    timestep: float = 1e-3, payload_mass: float = PAYLOAD_MASS) -> str:
    """MJCF text of the quadrotor with its rope and payload (the authors' scene, module notes).

    Args:
        rope_length: ``L``, m (>= 1e-3; 0.01 makes the payload move with the vehicle).
        rope: ``"tendon"`` (the paper's), ``"chain"`` or a :class:`Rope`.
        timestep: RK4 physics step, s (<= 1e-3, so that :data:`ROPE_SOLREF`'s 2 ms holds).
        payload_mass: kg.

    Returns:
        The XML: body ``vehicle`` (free joint ``vehicle``, origin at the CoM, sites
        ``rope_attachment`` and ``thrust1..4``), actuators ``motor1..4``, point masses
        (:func:`rope_nodes`, slide joints ``<name>_x/y/z``), tendons ``rope1..n`` and
        sensor ``rope_tension`` (the first segment's limit force).

    Raises:
        ConfigError: for a non-positive step, mass or length.
    """
    rope = as_rope(rope)
    _check_positive("timestep", timestep)
    _check_positive("payload_mass", payload_mass)
    _check_rope_length(rope_length)
    dz_rotor, dz_fuselage = _ROTOR_HEIGHT - COM_HEIGHT, _FUSELAGE_HEIGHT - COM_HEIGHT
    rotors = "\n".join(
        f'      <geom name="rotor{i + 1}" type="ellipsoid" size="{" ".join(map(str, _ROTOR_SIZE))}"'
        f' pos="{x} {y} {dz_rotor!r}" mass="{_ROTOR_MASS}" rgba="0.3 0.3 0.3 0.5"/>\n'
        f'      <site name="thrust{i + 1}" pos="{x} {y} {dz_rotor!r}"/>'
        for i, (x, y) in enumerate(_ROTOR_XY))
    motors = "\n".join(
        f'    <motor name="motor{i + 1}" site="thrust{i + 1}" ctrlrange="0 {MAX_THRUST}" '
        f'gear="0 0 1 0 0 {s * YAW_COEFFICIENT!r}"/>' for i, s in enumerate(_YAW_SIGNS))
    inertia = " ".join(map(repr, VEHICLE_INERTIA))
    nodes = rope_nodes(rope)
    bead_mass = rope.mass_fraction * payload_mass / max(1, rope.segments - 1)
    masses = "\n".join(_point_mass(n, 0.008, bead_mass, "0.8 0.6 0.2 1") for n in nodes[:-1])
    masses += "\n" + _point_mass("payload", _PAYLOAD_RADIUS, payload_mass, "0.9 0.2 0.2 1")
    limit = (f'limited="true" range="0 {rope_length / rope.segments!r}" width="0.006" '
             f'solreflimit="{" ".join(map(repr, rope.solref))}" '
             f'solimplimit="{" ".join(map(repr, rope.solimp))}"')
    tendons = "\n".join(
        f'    <spatial name="rope{k + 1}" {limit}><site site="{a}"/><site site="{b}"/></spatial>'
        for k, (a, b) in enumerate(zip(["rope_attachment"] + nodes[:-1], nodes, strict=True)))
    # The geoms carry the reference's masses for the record; <inertial> states the same mass
    # and inertia (module notes) so that MuJoCo keeps the body axes as principal axes.
    return f"""<mujoco model="quadrotor_payload">
  <compiler angle="radian" inertiafromgeom="auto" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="RK4" density="1.225" viscosity="1.8e-5"
          gravity="0 0 {-GRAVITY!r}"/>
  <worldbody>
    <light pos="0 0 10" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>
    <body name="vehicle" pos="0 0 2">
      <freejoint name="vehicle"/>
      <inertial pos="0 0 0" mass="{VEHICLE_MASS!r}" diaginertia="{inertia}"/>
{rotors}
      <geom name="fuselage" type="ellipsoid" size="{" ".join(map(str, _FUSELAGE_SIZE))}"
            pos="0 0 {dz_fuselage!r}" mass="{_FUSELAGE_MASS}" rgba="0.2 0.2 0.8 1"/>
      <site name="rope_attachment" pos="0 0 0"/>
    </body>
{masses}
  </worldbody>
  <tendon>
{tendons}
  </tendon>
  <sensor>
    <tendonlimitfrc name="rope_tension" tendon="rope1"/>
  </sensor>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


