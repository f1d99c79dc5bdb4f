"""Physics and data-generation tests of the MuJoCo quadrotor with a rope-suspended payload."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pandas as pd
import pytest
from conftest import assert_close

from hypermpc import bspline
from hypermpc.systems.drone import data as drone_data
from hypermpc.systems.drone import generate_drone_data, generate_episodes
from hypermpc.systems.drone.sim import (
    ALLOCATION,
    CHAIN,
    GRAVITY,
    PAYLOAD_MASS,
    VEHICLE_INERTIA,
    VEHICLE_MASS,
    DronePlant,
    DroneSimulator,
    Rope,
    build_drone_xml,
)

HOVER_STATE = np.array([0.0, 0.0, 2.0, 1.0] + [0.0] * 9)
CHAIN_MASS = CHAIN.mass_fraction * PAYLOAD_MASS


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, quaternion)
    return matrix.reshape(3, 3)


def test_vehicle_origin_is_the_centre_of_mass_with_body_principal_axes():
    model = mujoco.MjModel.from_xml_string(build_drone_xml())
    vehicle = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "vehicle")
    assert model.body_mass[vehicle] == pytest.approx(VEHICLE_MASS)
    assert_close(model.body_ipos[vehicle], np.zeros(3), atol=1e-15)
    assert_close(model.body_iquat[vehicle], [1.0, 0.0, 0.0, 0.0], atol=0.0)
    assert_close(model.body_inertia[vehicle], VEHICLE_INERTIA, rtol=1e-12)
    # The <inertial> element is the geoms' own mass distribution: let MuJoCo compute it from
    # the geoms instead and the CoM is still the body origin, the moments the same (MuJoCo
    # lists them in descending order, so it only permutes the axes).
    from_geoms = mujoco.MjModel.from_xml_string(
        build_drone_xml().replace('inertiafromgeom="auto"', 'inertiafromgeom="true"'))
    assert from_geoms.body_mass[vehicle] == pytest.approx(VEHICLE_MASS, rel=1e-12)
    assert_close(from_geoms.body_ipos[vehicle], np.zeros(3), atol=1e-15)
    assert_close(np.sort(from_geoms.body_inertia[vehicle]), np.sort(VEHICLE_INERTIA), rtol=1e-6)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert (model.opt.density, model.opt.viscosity) == (1.225, 1.8e-5)
    assert_close(model.opt.gravity, [0.0, 0.0, -GRAVITY])


def test_thrusts_give_the_documented_force_and_moments():
    sim = DroneSimulator()
    thrusts = np.array([2.0, 5.0, 7.0, 11.0])
    sim.data.ctrl[:4] = thrusts
    mujoco.mj_forward(sim.model, sim.data)
    # The free joint's generalised force: world force (level vehicle: body = world axes),
    # then the body-frame moment about the CoM.
    total, mx, my, mz = ALLOCATION @ thrusts
    assert_close(sim.data.qfrc_actuator[:6], [0.0, 0.0, total, mx, my, mz], atol=1e-12)
    assert mx == pytest.approx(0.18 * (-2 + 5 + 7 - 11))
    assert my == pytest.approx(0.14 * (2 + 5 - 7 - 11))
    assert mz == pytest.approx(0.0201 * (2 - 5 + 7 - 11))
    sim.data.ctrl[:4] = [20.0, -1.0, 0.0, 0.0]  # ctrlrange [0, 13]
    mujoco.mj_forward(sim.model, sim.data)
    assert sim.data.qfrc_actuator[2] == pytest.approx(13.0)


@pytest.mark.parametrize("rope", ["tendon", "chain"])
def test_hover_thrust_holds_the_vehicle_and_the_rope_carries_the_weight(rope):
    sim = DroneSimulator(rope=rope)
    hanging = PAYLOAD_MASS + (CHAIN_MASS if rope == "chain" else 0.0)
    hover = (VEHICLE_MASS + hanging) * GRAVITY / 4
    sim.reset(HOVER_STATE)
    for _ in range(100):
        observation = sim.step(np.full(4, hover))
    # the limit settles within µm of L (tendon) or < 1 mm (the chain's 4 limits in series)
    assert_close(observation[:3], HOVER_STATE[:3], atol=2e-4)
    assert_close(observation[7:], 0.0, atol=1e-3)
    assert_close(sim.rope_force, [0.0, 0.0, -hanging * GRAVITY], rtol=1e-4, atol=1e-9)
    assert sim.rope_tension == pytest.approx(hanging * GRAVITY, rel=1e-4)
    assert 0.0 < sim.rope_stretch < 1e-3
    assert_close(sim.payload_position, HOVER_STATE[:3] - [0, 0, 1], atol=1e-3)
    if rope == "tendon":  # the tension sensor is the tendon limit's row of efc_force
        d = sim.data
        rows = ((d.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)
                & (d.efc_id == mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_TENDON,
                                                 "rope1")))
        assert rows.sum() == 1 and d.efc_force[rows][0] == sim.rope_tension


@pytest.mark.parametrize("rope", ["tendon", "chain"])
def test_slack_rope_pulls_nothing_until_it_is_taut(rope):
    sim = DroneSimulator(rope=rope)
    vehicle_hover = VEHICLE_MASS * GRAVITY / 4  # keeps the vehicle still while the rope is slack
    sim.reset(HOVER_STATE, payload_position=[0.0, 0.0, 1.5])  # 0.5 m above the hanging point
    assert sim.rope_stretch == pytest.approx(-0.5)
    forces, heights = [], []
    for _ in range(40):
        sim.step(np.full(4, vehicle_hover))
        forces.append(sim.rope_force)
        heights.append(sim.payload_position[2])
    forces, heights = np.array(forces), np.array(heights)
    t = 0.01 * np.arange(1, 41)
    # Everything on the rope falls freely; the first segment, 0.5 m / n too short to begin
    # with, is taut after sqrt(2 · 0.5 / (n g)) (the tendon: 0.32 s, the chain: 0.16 s).
    segments = sim.rope.segments
    free = t < math.sqrt(2 * 0.5 / segments / GRAVITY) - 0.005
    assert free.sum() >= 15
    assert_close(forces[free], 0.0, atol=0.0)
    assert_close(heights[free], 1.5 - 0.5 * GRAVITY * t[free] ** 2, atol=2e-3)  # drag: ~0.1 %
    assert np.linalg.norm(forces, axis=1).max() > 2 * PAYLOAD_MASS * GRAVITY  # caught: a jerk


def test_short_rope_payload_moves_with_the_vehicle():
    sim = DroneSimulator(rope_length=1.0)
    model = sim.model
    sim.set_rope_length(0.01)  # no rebuild
    assert sim.model is model and sim.rope_length == 0.01
    sim.reset(HOVER_STATE)
    assert_close(sim.payload_position, [0.0, 0.0, 1.99], atol=1e-9)
    # climb, roll and yaw for 0.5 s: rotors 2, 3 harder (roll), 1, 3 more than 2, 4 (yaw)
    hover = (VEHICLE_MASS + PAYLOAD_MASS) * GRAVITY / 4
    for _ in range(50):
        observation = sim.step(hover * np.array([1.25, 1.3, 1.4, 1.2]))
        assert np.linalg.norm(sim.payload_position - observation[:3]) < 0.0102
        assert_close(sim.payload_velocity, observation[7:10], atol=0.05)
    assert observation[2] > 2.1 and abs(observation[10]) > 0.5  # it did climb and roll
    assert sim.rope_tension > 0.0


def test_plant_steps_finer_and_matches_the_data_simulator():
    plant = DronePlant()
    assert plant.simulator.timestep == 1e-4 and plant.simulator.substeps == 100
    data = generate_episodes(1, seed=2, episode_s=1.5, n_threads=1)
    coarse = data["states"][0]
    observation = plant.reset(coarse[0])
    hidden = plant.hidden()
    assert set(hidden) == {"rope_fx", "rope_fy", "rope_fz", "rope_tension", "payload_x",
                           "payload_y", "payload_z"}
    assert hidden["payload_z"] == pytest.approx(1.0) and hidden["rope_tension"] > 4.0
    for i in range(149):
        observation = plant.step(data["thrusts"][0, i])
    # RK4 at 1e-3 s and 1e-4 s agree to well under a millimetre over 1.5 s
    assert_close(observation[:3], coarse[149, :3], atol=1e-4)
    assert_close(observation[7:], coarse[149, 7:], atol=1e-3)
    hidden = plant.hidden()
    assert_close([hidden["rope_fx"], hidden["rope_fy"], hidden["rope_fz"]],
                 data["rope_force"][0, 149], rtol=1e-2, atol=1e-3)


def test_recorded_columns_follow_the_state_conventions():
    data = generate_episodes(2, seed=3, episode_s=6.0, n_threads=2)
    states, dt = data["states"], 0.01
    assert_close(np.linalg.norm(states[..., 3:7], axis=-1), 1.0, atol=1e-12)
    # the velocity is the world-frame derivative of the CoM position (central differences;
    # the largest errors are where the rope snaps taut within a sample)
    slope = (states[:, 2:, :3] - states[:, :-2, :3]) / (2 * dt)
    error = np.abs(slope - states[:, 1:-1, 7:10])
    assert np.median(error) < 1e-3 and np.quantile(error, 0.99) < 3e-2
    body = np.einsum("etji,etj->eti", [[_rotation(q) for q in e] for e in states[:, 1:-1, 3:7]],
                     states[:, 1:-1, 7:10])  # what a body-frame velocity would have been
    assert np.quantile(np.abs(slope - body), 0.99) > 1.0
    # the angular velocity is the body-frame one: ω = 2 q* ⊗ q̇
    q, q_dot = states[:, 1:-1, 3:7], (states[:, 2:, 3:7] - states[:, :-2, 3:7]) / (2 * dt)
    w, x, y, z = (q[..., k] for k in range(4))
    dw, dx, dy, dz = (q_dot[..., k] for k in range(4))
    omega = 2 * np.stack([w * dx - x * dw - y * dz + z * dy,
                          w * dy + x * dz - y * dw - z * dx,
                          w * dz - x * dy + y * dx - z * dw], axis=-1)
    assert np.quantile(np.abs(omega - states[:, 1:-1, 10:13]), 0.99) < 3e-2
    # a world-frame payload velocity, and a rope force along the rope, pulling the vehicle
    p = data["payload_position"]
    p_slope = (p[:, 2:] - p[:, :-2]) / (2 * dt)
    assert np.median(np.abs(p_slope - data["payload_velocity"][:, 1:-1])) < 1e-3
    taut = data["rope_tension"] > 0
    direction = (p - states[..., :3])[taut]
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    assert_close(data["rope_force"][taut], direction * data["rope_tension"][taut][:, None],
                 rtol=1e-12, atol=1e-12)
    assert np.all((data["thrusts"] >= 0) & (data["thrusts"] <= 13))


def test_rows_replay_on_the_simulator_and_references_follow_the_seed():
    data = generate_episodes(2, seed=4, episode_s=2.0, n_threads=1)
    # Row i's thrusts drive state i -> i+1; the generator skips collision detection, the
    # replay does not: the same states, bit for bit (nothing touches the floor up there).
    sim = DroneSimulator()
    sim.reset(data["states"][1, 0])
    for i in range(199):
        np.testing.assert_array_equal(sim.step(data["thrusts"][1, i]), data["states"][1, i + 1])
    np.testing.assert_array_equal(sim.rope_force, data["rope_force"][1, 199])
    rng = np.random.default_rng(4)
    points = rng.uniform(-1.0, 1.0, size=(2, 4, 25))
    points[:, :, [0, -1]] = 0.0
    gains = np.stack([rng.uniform(1.5, 6.0, 2), rng.uniform(3, 15, 2), rng.uniform(3, 15, 2)], 1)
    s = bspline.evaluate(points.reshape(8, 25).T, np.linspace(0, 1, 200)).T.reshape(2, 4, 200)
    expected = np.stack([2 * s[:, 0] + 4.5, 0.5 * s[:, 1], 0.5 * s[:, 2], math.pi * s[:, 3]], -1)
    assert_close(data["references"][:, 101:], expected[:, 101:], rtol=0, atol=1e-12)
    warmup = np.broadcast_to([2.0, 0.0, 0.0, 0.0], (2, 101, 4))  # t <= 1 s
    assert_close(data["references"][:, :101], warmup, atol=0)
    assert_close(data["gains"], gains, atol=0)


def test_rope_stretches_by_less_than_one_percent_while_flying():
    data = generate_episodes(2, seed=0, episode_s=10.0, n_threads=2)
    distance = np.linalg.norm(data["payload_position"] - data["states"][..., :3], axis=-1)
    assert distance.max() < 1.01
    assert data["rope_tension"].max() > 5 * PAYLOAD_MASS * GRAVITY  # it did snap taut
    assert np.mean(data["rope_tension"] == 0) > 0.01  # and it went slack


def test_generation_is_deterministic_and_independent_of_threads():
    kwargs = dict(n_episodes=3, seed=7, episode_s=1.5)
    one = generate_episodes(**kwargs, n_threads=1)
    two = generate_episodes(**kwargs, n_threads=2)
    three = generate_episodes(**kwargs, n_threads=3)
    other = generate_episodes(**{**kwargs, "seed": 8}, n_threads=1)
    assert set(one) == {"t", "states", "thrusts", "payload_position", "payload_velocity",
                        "rope_force", "rope_tension", "references", "gains", "redraws"}
    for key in one:
        np.testing.assert_array_equal(one[key], two[key], err_msg=key)
        np.testing.assert_array_equal(one[key], three[key], err_msg=key)
    assert not np.array_equal(one["states"], other["states"])
    assert one["states"].shape == (3, 150, 13) and one["thrusts"].shape == (3, 150, 4)
    assert_close(one["t"], np.arange(150) * 0.01)


def test_episodes_leaving_the_altitude_range_are_redrawn(monkeypatch):
    monkeypatch.setattr(drone_data, "ALTITUDE_RANGE", (0.5, 6.0))
    one = generate_episodes(4, seed=0, episode_s=4.0, n_threads=1)
    two = generate_episodes(4, seed=0, episode_s=4.0, n_threads=2)
    for key in one:
        np.testing.assert_array_equal(one[key], two[key], err_msg=key)
    assert one["redraws"].sum() > 0 and one["states"][..., 2].max() <= 6.0
    monkeypatch.setattr(drone_data, "ALTITUDE_RANGE", (0.5, 2.5))
    with pytest.raises(RuntimeError, match="altitude range"):
        generate_episodes(1, seed=0, episode_s=2.0)


def test_generate_drone_data_writes_the_dataset(tmp_path):
    folder = generate_drone_data(tmp_path / "drone", n_episodes=2, seed=1, episode_s=0.5)
    schema = json.loads((folder / "schema.json").read_text())
    table = pd.read_parquet(folder / "episodes.parquet")
    assert schema["model"] == "quadrotor" and schema["sample_time"] == 0.01
    assert list(schema["states"]) == ["x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
                                      "bx", "by", "bz"]
    assert list(schema["controls"]) == ["t1", "t2", "t3", "t4"]
    assert set(schema["extras"]) == {
        "payload_x", "payload_y", "payload_z", "payload_vx", "payload_vy", "payload_vz",
        "rope_fx", "rope_fy", "rope_fz", "rope_tension", "ref_z", "ref_roll", "ref_pitch",
        "ref_yaw"}
    assert schema["units"]["t1"] == "N" and schema["units"]["bx"] == "rad/s"
    assert len(table) == 100 and table["episode"].nunique() == 2
    data = generate_episodes(2, seed=1, episode_s=0.5, n_threads=1)
    first = table[table["episode"] == "episode_0"]
    np.testing.assert_array_equal(first["t2"], data["thrusts"][0, :, 1])  # not t1 again
    np.testing.assert_array_equal(first["rope_fz"], data["rope_force"][0, :, 2])


def test_bad_arguments_are_rejected_with_a_reason():
    with pytest.raises(ValueError, match="rope must be"):
        DroneSimulator(rope="rubber")
    with pytest.raises(ValueError, match="rope_length"):
        DroneSimulator(rope_length=0.0)
    with pytest.raises(ValueError, match="rope_length must be >= 0.001"):
        DroneSimulator().set_rope_length(1e-4)
    with pytest.raises(ValueError, match="integer multiple"):
        DroneSimulator(timestep=3e-3)
    with pytest.raises(ValueError, match="payload_mass"):
        DroneSimulator(payload_mass=-0.5)
    with pytest.raises(ValueError, match="mass_fraction"):
        Rope(segments=3)
    with pytest.raises(ValueError, match="segments"):
        Rope(segments=0)
    sim = DroneSimulator()
    with pytest.raises(ValueError, match="thrusts must be 4 finite"):
        sim.step([1.0, 2.0, float("nan"), 3.0])
    with pytest.raises(ValueError, match="thrusts must be 4"):
        sim.step([1.0, 2.0])
    with pytest.raises(ValueError, match="unit quaternion"):
        sim.reset([0, 0, 2, 0, 0, 0, 0] + [0] * 6)
    with pytest.raises(ValueError, match="state must be 13"):
        sim.reset(np.zeros(12))
    with pytest.raises(ValueError, match="n_episodes"):
        generate_episodes(0, seed=0)
    with pytest.raises(ValueError, match="n_threads"):
        generate_episodes(1, seed=0, n_threads=0)
    with pytest.raises(ValueError, match="episode_s"):
        generate_episodes(1, seed=0, episode_s=float("inf"))
    with pytest.raises(ValueError, match="too heavy"):
        generate_episodes(1, seed=0, payload_mass=3.0)
