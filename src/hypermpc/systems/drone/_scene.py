"""The MuJoCo scene of the quadrotor with a rope-suspended payload: geometry, ropes, MJCF.

The scene follows reference §4.1 (``drone_sim.py``, built on the Menagerie Skydio X2), from
primitive geoms only: four rotor ellipsoids of 0.25 kg and a fuselage ellipsoid of 0.325 kg
(1.325 kg in all), four thrust motors at the rotors, a floor at z = 0, and a 0.5 kg point
mass on a massless, length-limited spatial tendon (the paper's "rope attached at the centre
of mass", §C.1). Fluid drag is on (air density and viscosity), as in the reference.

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
  by well under 1 % in the datasets; the payload starts hanging at rest, not stretched.
- A second rope, :class:`ChainRope` (beyond the paper): a chain of capsules on ball joints.

The simulator is :mod:`hypermpc.systems.drone.sim` (which re-exports the public names here).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = [
    "GRAVITY", "VEHICLE_MASS", "PAYLOAD_MASS", "ROLL_ARM", "PITCH_ARM", "YAW_COEFFICIENT",
    "MAX_THRUST", "COM_HEIGHT", "VEHICLE_INERTIA", "ALLOCATION", "ROPE_SOLREF", "ROPE_SOLIMP",
    "STATE_NAMES", "TendonRope", "ChainRope", "as_rope", "build_drone_xml",
]

GRAVITY = 9.81
"""Gravitational acceleration of the simulator, m/s² (MuJoCo's default, which the
reference's scene and PID use; its analytic model's ``g0 = 9.80665`` differs by 0.04 %)."""

VEHICLE_MASS = 1.325
"""Mass of the vehicle, kg (reference §4.1, paper §C.1): 4 rotors of 0.25 + fuselage 0.325."""

PAYLOAD_MASS = 0.5
"""Default payload mass, kg (the paper's main setting)."""

ROLL_ARM = 0.18
"""Lateral distance of each rotor from the roll axis, m: ``Mx = 0.18 (-u1 + u2 + u3 - u4)``."""

PITCH_ARM = 0.14
"""Longitudinal distance of each rotor from the pitch axis, m: ``My = 0.14 (u1 + u2 - u3 - u4)``."""

YAW_COEFFICIENT = 0.0201
"""Yaw moment per newton of thrust, N m/N: ``Mz = c (u1 - u2 + u3 - u4)`` (Menagerie X2)."""

MAX_THRUST = 13.0
"""Upper end of each motor's ``ctrlrange`` [0, 13], N (reference §4.1)."""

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

ROPE_SOLREF = (0.004, 1.0)
"""``solreflimit`` of the tendon rope: time constant 4 ms (MuJoCo needs >= 2 physics steps of
1e-3 s), critical damping; MuJoCo's 20 ms lets the rope stretch by a few % when it snaps taut."""

ROPE_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
"""``solimplimit`` of the tendon rope: impedance close to 1, so a steady pull stretches it by
only ≈ 1e-5 m per g of the payload."""

STATE_NAMES = ("x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "bx", "by", "bz")
"""Names of the 13 state entries, in order (the dataset's state columns)."""

_MIN_ROPE_LENGTH = 1e-3


def _check_positive(name: str, value: float, allow_zero: bool = False) -> None:
    ok = isinstance(value, numbers.Real) and (value >= 0 if allow_zero else value > 0)
    if not (ok and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number {'>=' if allow_zero else '>'} 0, "
                         f"got {value!r}")


@dataclass(frozen=True)
class TendonRope:
    """The paper's rope: a massless spatial tendon, taut at ``L``, slack when shorter.

    Its length is changed without rebuilding the model (``model.tendon_range``).
    """

    solref: tuple[float, float] = ROPE_SOLREF
    solimp: tuple[float, float, float, float, float] = ROPE_SOLIMP


@dataclass(frozen=True)
class ChainRope:
    """A rope with mass and bending (not in the paper): capsules joined by ball joints.

    MuJoCo's cable plugin and ``<composite>`` are not in the current wheel, so the chain is
    written out; changing its length rebuilds the model.

    Attributes:
        n_links: number of links (equal lengths ``L / n_links``).
        mass_fraction: the chain's total mass as a fraction of the payload's.
        radius: capsule radius, m.
        damping: ball-joint damping, N m s/rad (a little internal friction of the rope).
    """

    n_links: int = 6
    mass_fraction: float = 0.05
    radius: float = 0.005
    damping: float = 2e-5

    def __post_init__(self) -> None:
        if int(self.n_links) != self.n_links or self.n_links < 1:
            raise ValueError(f"ChainRope.n_links must be an integer >= 1, got {self.n_links!r}")
        for name in ("mass_fraction", "radius"):
            _check_positive(f"ChainRope.{name}", getattr(self, name))
        _check_positive("ChainRope.damping", self.damping, allow_zero=True)


_ROPES = {"tendon": TendonRope(), "chain": ChainRope()}


def as_rope(rope: str | TendonRope | ChainRope) -> TendonRope | ChainRope:
    """The rope object for ``"tendon"``, ``"chain"`` or a rope object (returned as is)."""
    if isinstance(rope, TendonRope | ChainRope):
        return rope
    if isinstance(rope, str) and rope in _ROPES:
        return _ROPES[rope]
    raise ValueError(f"rope must be 'tendon', 'chain', a TendonRope or a ChainRope, got "
                     f"{rope!r}")


def _check_rope_length(rope: TendonRope | ChainRope, length: float) -> None:
    _check_positive("rope_length", length)
    if length < _MIN_ROPE_LENGTH:
        raise ValueError(f"rope_length must be >= {_MIN_ROPE_LENGTH} m, got {length!r} (use "
                         "0.01 m for a payload that moves with the vehicle)")
    if isinstance(rope, ChainRope) and length < 4 * rope.n_links * rope.radius:
        raise ValueError(f"rope_length {length!r} m is too short for a chain of "
                         f"{rope.n_links} links of radius {rope.radius} m (each link must be "
                         "at least 4 radii long); use rope='tendon' for a short rope")


def _chain_xml(rope: ChainRope, length: float, payload_mass: float) -> str:
    link, mass = length / rope.n_links, rope.mass_fraction * payload_mass / rope.n_links
    opened, closing = [], []
    for k in range(rope.n_links):
        pos = "0 0 0" if k == 0 else f"0 0 {-link!r}"
        opened.append(
            f'<body name="rope_link{k + 1}" pos="{pos}">'
            f'<joint name="rope_joint{k + 1}" type="ball" damping="{rope.damping!r}"/>'
            f'<geom type="capsule" fromto="0 0 0 0 0 {-link!r}" size="{rope.radius!r}" '
            f'mass="{mass!r}" contype="0" conaffinity="0" rgba="0.8 0.6 0.2 1"/>')
        closing.append("</body>")
    payload = (f'<body name="payload" pos="0 0 {-link!r}"><geom type="sphere" '
               f'size="{_PAYLOAD_RADIUS}" mass="{payload_mass!r}" contype="0" conaffinity="0" '
               'rgba="0.9 0.2 0.2 1"/></body>')
    return "".join(opened) + payload + "".join(closing)


def build_drone_xml(rope_length: float = 1.0, rope: str | TendonRope | ChainRope = "tendon",
                    timestep: float = 1e-3, payload_mass: float = PAYLOAD_MASS) -> str:
    """MJCF text of the quadrotor with its rope and payload (reference §4.1, module notes).

    Args:
        rope_length: ``L``, m (>= 1e-3; 0.01 makes the payload move with the vehicle).
        rope: ``"tendon"`` (the paper's), ``"chain"`` or a :class:`TendonRope` /
            :class:`ChainRope` with its own options.
        timestep: RK4 physics step, s.
        payload_mass: kg.

    Returns:
        The XML; body ``vehicle`` (free joint ``vehicle``, its origin at the CoM, sites
        ``rope_attachment`` and ``thrust1..4``), actuators ``motor1..4``, body ``payload``
        and either tendon ``rope`` or bodies ``rope_link1..n``.

    Raises:
        ValueError: for a non-positive step, mass or length, or a chain too short for its links.
    """
    rope = as_rope(rope)
    _check_positive("timestep", timestep)
    _check_positive("payload_mass", payload_mass)
    _check_rope_length(rope, rope_length)
    dz_rotor, dz_fuselage = _ROTOR_HEIGHT - COM_HEIGHT, _FUSELAGE_HEIGHT - COM_HEIGHT
    rotors = "\n".join(
        f'      <geom name="rotor{i + 1}" type="ellipsoid" size="{" ".join(map(str, _ROTOR_SIZE))}"'
        f' pos="{x} {y} {dz_rotor!r}" mass="{_ROTOR_MASS}" rgba="0.3 0.3 0.3 0.5"/>\n'
        f'      <site name="thrust{i + 1}" pos="{x} {y} {dz_rotor!r}"/>'
        for i, (x, y) in enumerate(_ROTOR_XY))
    motors = "\n".join(
        f'    <motor name="motor{i + 1}" site="thrust{i + 1}" ctrlrange="0 {MAX_THRUST}" '
        f'gear="0 0 1 0 0 {s * YAW_COEFFICIENT!r}"/>' for i, s in enumerate(_YAW_SIGNS))
    inertia = " ".join(repr(v) for v in VEHICLE_INERTIA)
    if isinstance(rope, TendonRope):
        payload = (
            '    <body name="payload">\n'
            + "".join(f'      <joint name="payload_{a}" type="slide" axis="{axis}"/>\n'
                      for a, axis in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")))
            + f'      <geom type="sphere" size="{_PAYLOAD_RADIUS}" mass="{payload_mass!r}" '
            'contype="0" conaffinity="0" rgba="0.9 0.2 0.2 1"/>\n'
            '      <site name="payload"/>\n    </body>')
        chain = ""
        tendon = (
            f'  <tendon>\n    <spatial name="rope" limited="true" range="0 {rope_length!r}" '
            f'width="0.006" solreflimit="{" ".join(map(repr, rope.solref))}" '
            f'solimplimit="{" ".join(map(repr, rope.solimp))}">\n'
            '      <site site="rope_attachment"/><site site="payload"/>\n'
            '    </spatial>\n  </tendon>\n'
            '  <sensor><tendonlimitfrc name="rope_tension" tendon="rope"/></sensor>')
    else:
        payload, tendon = "", ""
        chain = "      " + _chain_xml(rope, rope_length, payload_mass)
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
{chain}
    </body>
{payload}
  </worldbody>
{tendon}
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def _substeps(sample_time: float, timestep: float) -> int:
    _check_positive("sample_time", sample_time)
    _check_positive("timestep", timestep)
    k = round(sample_time / timestep)
    if k < 1 or abs(k * timestep - sample_time) > 1e-9 * sample_time:
        raise ValueError(f"sample_time {sample_time!r} s must be an integer multiple of the "
                         f"physics timestep {timestep!r} s")
    return k
