"""Physics and data-generation tests of the MuJoCo pendulum with backlash."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hypermpc import bspline
from hypermpc.systems.pendulum import PendulumSimulator, build_pendulum_xml, generate_episodes
from hypermpc.systems.pendulum.sim import MOTOR_INERTIA

GRAVITY = 9.81
LIMIT = math.radians(15.0)


def _crossing_times(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Upward zero crossings of ``x(t)``, linearly interpolated between samples."""
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    return t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])


def test_model_structure_decoration_is_massless():
    model = mujoco.MjModel.from_xml_string(build_pendulum_xml())
    gear = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "gear")
    link = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link_body")
    assert model.body_mass[gear] < 1e-5
    assert model.body_inertia[gear, 1] == pytest.approx(MOTOR_INERTIA)
    assert model.body_mass[link] == pytest.approx(1.0)
    # Uniform rod about its end: I = m (l²/3 + r²/4) with r = 0.01 m.
    pivot_inertia = model.body_inertia[link, 1] + 1.0 * 0.25**2
    assert pivot_inertia == pytest.approx(0.5**2 / 3 + 0.01**2 / 4, rel=1e-6)
    spheres = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
    assert len(spheres) == 20
    assert np.allclose(np.linalg.norm(model.geom_pos[spheres][:, [0, 2]], axis=1), 0.2)
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    backlash = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "backlash")
    assert model.jnt_limited[backlash]
    np.testing.assert_allclose(model.jnt_range[backlash], [-LIMIT, LIMIT], rtol=1e-12)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.timestep == 1e-4


def test_small_oscillation_period_of_uniform_rod():
    # Without backlash or damping the link is a uniform rod pivoting at its end, turning
    # with the motor's rotor: T = 2π sqrt((m l²/3 + I_m) / (m g l / 2)). The rod's radius
    # (r²/4 vs l²/3: +0.015 %) and the 0.05 rad amplitude (+θ²/16 = 0.016 %) shift the
    # period by far less than the 0.2 % tolerance.
    sim = PendulumSimulator(backlash_deg=None, damping=0.0, sample_time=0.001)
    sim.reset(0.05, 0.0)
    n = 6000
    q = np.array([sim.step(0.0)[0] for _ in range(n)])
    t = (np.arange(n) + 1) * sim.sample_time
    periods = np.diff(_crossing_times(t, q))
    assert len(periods) >= 2
    expected = 2 * math.pi * math.sqrt((0.5**2 / 3 + MOTOR_INERTIA) / (GRAVITY * 0.5 / 2))
    np.testing.assert_allclose(periods, expected, rtol=2e-3)
    # Energy is conserved without damping: the amplitude stays at 0.05 rad.
    assert np.max(np.abs(q)) == pytest.approx(0.05, rel=1e-3)


def test_backlash_stays_at_limit_and_contact_flips_on_torque_reversal():
    sim = PendulumSimulator(backlash_deg=15.0)
    assert sim.backlash_limit == pytest.approx(LIMIT)
    sim.reset(0.0, 0.0)
    assert not sim.in_contact  # the gears start centred
    angles, contact = [], []
    for i in range(200):
        sim.step(1.0 if i < 100 else -1.0)
        angles.append(sim.backlash_angle)
        contact.append(sim.in_contact)
    angles, contact = np.array(angles), np.array(contact)
    # The stop is a soft constraint: allow 25 % overshoot on impact.
    assert np.max(np.abs(angles)) < 1.25 * LIMIT
    # A positive motor torque makes the motor lead the link: q_backlash at -limit.
    assert contact[50:100].all() and np.all(angles[50:100] < -0.98 * LIMIT)
    assert contact[150:].all() and np.all(angles[150:] > 0.98 * LIMIT)
    # After the reversal the gears separate, cross the play and meet on the other side.
    after = contact[100:150]
    assert not after.all()
    first_free = np.argmin(after)
    assert after[first_free:].any()
    # Pressed against the stop the penetration is tiny (stiff stop, BACKLASH_SOLIMP).
    assert np.all(np.abs(np.abs(angles[150:]) - LIMIT) < 0.02 * LIMIT)


def test_torque_does_not_reach_link_in_free_play():
    # Centred gears, no gravity torque (hanging at rest): a small torque first turns only
    # the motor, so the link does not move until the play (15°) is taken up.
    sim = PendulumSimulator(backlash_deg=15.0)
    sim.reset(0.0, 0.0)
    q, dq = sim.step(0.1)
    assert abs(q) < 1e-9 and abs(dq) < 1e-9 and not sim.in_contact
    rigid = PendulumSimulator(backlash_deg=None)
    rigid.reset(0.0, 0.0)
    _, dq_rigid = rigid.step(0.1)
    # Rigid link from rest: dq ≈ τ Δt / I with I = m l² / 3 + I_m (damping, gravity: < 0.5 %).
    assert dq_rigid == pytest.approx(0.1 * 0.01 / (0.5**2 / 3 + MOTOR_INERTIA), rel=1e-2)


def test_generate_episodes_deterministic_and_thread_independent():
    kwargs = dict(n_episodes=3, seed=7, episode_s=0.5)
    one = generate_episodes(**kwargs, n_threads=1)
    two = generate_episodes(**kwargs, n_threads=2)
    again = generate_episodes(**kwargs, n_threads=2)
    other = generate_episodes(**{**kwargs, "seed": 8}, n_threads=1)
    assert set(one) == {"t", "q", "dq", "tau", "backlash", "dbacklash", "contact"}
    for key in one:
        np.testing.assert_array_equal(one[key], two[key], err_msg=key)
        np.testing.assert_array_equal(one[key], again[key], err_msg=key)
        assert one[key].dtype == np.float64
    assert not np.array_equal(one["q"], other["q"])

    n_samples = 50
    np.testing.assert_allclose(one["t"], np.arange(n_samples) * 0.01)
    for key in ("q", "dq", "tau", "backlash", "dbacklash", "contact"):
        assert one[key].shape == (3, n_samples), key
    tau = one["tau"]
    assert np.all(np.abs(tau) <= 1.0)
    np.testing.assert_array_equal(tau[:, 0], 0.0)
    np.testing.assert_array_equal(tau[:, -1], 0.0)  # the last control point is 0 too
    assert np.all(np.abs(one["q"][:, 0]) < math.pi)
    assert np.all(np.abs(one["dq"][:, 0]) < 10.0)
    np.testing.assert_array_equal(one["backlash"][:, 0], 0.0)
    np.testing.assert_array_equal(one["dbacklash"][:, 0], 0.0)
    assert set(np.unique(one["contact"])) <= {0.0, 1.0}
    assert np.all(np.abs(one["backlash"]) < 1.25 * LIMIT)


def test_generate_episodes_rows_match_the_simulator_and_spline():
    data = generate_episodes(2, seed=3, episode_s=0.3, n_threads=1)
    # The torque is 2 × a degree-4 clamped spline of 15 points, clipped: its control points
    # are the first draws of default_rng(seed).
    rng = np.random.default_rng(3)
    cp = rng.uniform(-1.0, 1.0, size=(2, 15))
    cp[:, [0, -1]] = 0.0
    expected_tau = np.clip(2 * bspline.evaluate(cp.T, np.linspace(0, 1, 30)).T, -1, 1)
    np.testing.assert_allclose(data["tau"], expected_tau, rtol=0, atol=1e-15)
    # Row i is the state at t_i; tau[i] acts during [t_i, t_{i+1}).
    sim = PendulumSimulator()
    sim.reset(data["q"][1, 0], data["dq"][1, 0])
    for i in range(29):
        obs = sim.step(data["tau"][1, i])
        np.testing.assert_array_equal(obs, [data["q"][1, i + 1], data["dq"][1, i + 1]])
        assert sim.backlash_angle == data["backlash"][1, i + 1]
        assert float(sim.in_contact) == data["contact"][1, i + 1]


def test_bang_bang_episodes_follow_the_unchanged_spline_episodes():
    plain = generate_episodes(2, seed=5, episode_s=3.0, n_threads=1)
    mixed = generate_episodes(2, seed=5, episode_s=3.0, n_threads=2, bang_bang_episodes=3)
    for key in ("q", "dq", "tau", "backlash", "contact"):
        assert mixed[key].shape == (5, 300), key
        np.testing.assert_array_equal(mixed[key][:2], plain[key], err_msg=key)
    bang = mixed["tau"][2:]
    assert np.all(np.abs(bang) <= 1.0)
    assert np.mean(np.abs(bang) == 1.0) > 0.5  # mostly saturated, like a swing-up plan
    # piecewise constant: a level change at most every 3 samples (segments >= 0.03 s)
    for row in bang:
        changes = np.flatnonzero(np.diff(row) != 0)
        assert len(changes) >= 2 and np.diff(changes).min() >= 3
    # the plant really ran them: states differ from the spline episodes and move
    assert np.all(np.ptp(mixed["q"][2:], axis=1) > 0.1)
    with pytest.raises(ValueError, match="bang_bang_episodes"):
        generate_episodes(1, seed=0, episode_s=0.1, bang_bang_episodes=-1)


def test_timestep_1e5_matches_1e4():
    # RK4 is 4th order between contact events; the joint limit switching on inside a step
    # adds a first-order error per impact. Over 0.5 s with several impacts the two steps
    # differ by ~2e-4 rad in q (measured); 5× that bounds the integration error, while an
    # unresolved stiff stop (2 ms) would give errors of order 0.1 rad.
    def trajectory(timestep: float) -> np.ndarray:
        sim = PendulumSimulator(timestep=timestep)
        sim.reset(0.3, 4.0)
        rows = []
        for i in range(50):
            obs = sim.step(math.copysign(1.0, math.sin(2 * math.pi * i / 20)))
            rows.append([*obs, sim.backlash_angle])
        return np.array(rows)

    coarse, fine = trajectory(1e-4), trajectory(1e-5)
    np.testing.assert_allclose(coarse[:, 0], fine[:, 0], rtol=0, atol=1e-3)
    np.testing.assert_allclose(coarse[:, 1], fine[:, 1], rtol=0, atol=3e-2)
    np.testing.assert_allclose(coarse[:, 2], fine[:, 2], rtol=0, atol=3e-3)


def test_no_backlash_variant_has_no_play():
    sim = PendulumSimulator(backlash_deg=None)
    sim.reset(1.0, -2.0)
    assert sim.in_contact
    sim.step(0.5)
    assert sim.in_contact and sim.backlash_angle == 0.0 and sim.backlash_velocity == 0.0
    model = sim.model
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "backlash") == -1
    assert model.nv == 1

    data = generate_episodes(2, seed=1, backlash_deg=None, episode_s=0.2)
    np.testing.assert_array_equal(data["backlash"], 0.0)
    np.testing.assert_array_equal(data["dbacklash"], 0.0)
    np.testing.assert_array_equal(data["contact"], 1.0)


def test_bad_arguments_are_rejected_with_a_reason():
    with pytest.raises(ValueError, match="integer multiple"):
        PendulumSimulator(timestep=1e-4, sample_time=0.01005)
    with pytest.raises(ValueError, match="too long for damping"):
        build_pendulum_xml(timestep=1e-3, motor_inertia=1e-5)
    with pytest.raises(ValueError, match="n_episodes"):
        generate_episodes(0, seed=0)
    with pytest.raises(ValueError, match="torque must be finite"):
        PendulumSimulator().step(float("nan"))
