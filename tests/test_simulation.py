"""The ORCA crowd in the scenarios: safety, progress, personality signal, determinism, bad input."""

import numpy as np
import pytest
from crowd_sim_node.errors import CrowdSimError
from crowd_sim_node.simulation import SimConfig, Simulation, parse_crowd
from personality_estimator.units import BODY_RADIUS_M

STILL = np.zeros(2)


def run(sim: Simulation, steps: int, record=None):
    for _ in range(steps):
        sim.step(STILL, 0.0)
        if record is not None:
            record(sim)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["room", "ring"])
@pytest.mark.parametrize("num_humans", [30, 100])
def test_no_overlaps_and_everyone_keeps_moving_over_5000_steps(scenario, num_humans):
    sim = Simulation(SimConfig(scenario=scenario, num_humans=num_humans, seed=7))
    closest = []
    angle = np.zeros(num_humans)
    travelled = np.zeros(num_humans)

    def record(s):
        closest.append(s.min_human_distance())
        if s.step_index > 2500:
            p = s.positions[:-1]
            travelled[:] += np.linalg.norm(s.velocities[:-1], axis=1) * s.config.dt_s
            q = p - s.velocities[:-1] * s.config.dt_s  # previous position
            angle[:] += (q[:, 0] * p[:, 1] - q[:, 1] * p[:, 0]) / np.maximum(np.sum(p * p, axis=1), 1e-9)

    arrivals_half = None
    for _ in range(2):
        run(sim, 2500, record)
        arrivals_half = sim.arrivals.copy() if arrivals_half is None else sim.arrivals - arrivals_half
    assert min(closest) > 2 * BODY_RADIUS_M - 1e-6, f"bodies overlapped: closest centre distance {min(closest):.3f} m"
    # ORCA itself keeps the bodies apart: contacts needing separation stay rare
    assert sim.contacts_separated <= 1e-3 * num_humans * 5000, f"{sim.contacts_separated} contacts separated"
    assert np.all(sim.scenario.contains(sim.positions[:-1], margin_m=BODY_RADIUS_M - 1e-6))
    # no permanent deadlock: over the second half everyone walks, and goals keep being reached
    assert np.all(travelled > 5.0), f"someone stood still: min distance walked {travelled.min():.2f} m"
    if scenario == "room":
        assert arrivals_half.sum() >= num_humans
    else:
        assert np.all(angle > 0.5), "everyone circulates counter-clockwise"


def test_aggressive_humans_walk_faster_and_pass_closer_than_shy_ones():
    sim = Simulation(SimConfig(scenario="room", num_humans=30, crowd="aggressive=0.5,shy=0.5", seed=3))
    aggressive = np.array([h.category == "aggressive" for h in sim.humans])
    speeds, gaps = [], []

    def record(s):
        p = s.positions[:-1]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        speeds.append(np.linalg.norm(s.velocities[:-1], axis=1))
        gaps.append(d.min(axis=1))

    run(sim, 800, record)
    speeds, gaps = np.array(speeds), np.array(gaps)
    assert speeds[:, aggressive].mean() > speeds[:, ~aggressive].mean() + 0.05
    # closest approach to anyone, averaged over the run
    assert gaps[:, aggressive].mean() < gaps[:, ~aggressive].mean()


def test_same_seed_same_world_other_seed_other_world():
    a, b, c = (Simulation(SimConfig(scenario="ring", num_humans=12, seed=s)) for s in (1, 1, 2))
    for sim in (a, b, c):
        run(sim, 50)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.allclose(a.positions, c.positions)


def test_crowd_mix_rounds_to_exact_counts():
    categories = parse_crowd("aggressive=0.33,normal=0.33,shy=0.34", 100)
    assert [categories.count(c) for c in ("aggressive", "normal", "shy")] == [33, 33, 34]
    sim = Simulation(SimConfig(num_humans=6, crowd="shy=1"))
    assert {h.category for h in sim.humans} == {"shy"}
    np.testing.assert_allclose(sim.humans[0].expression.pen_expressed, [-0.307, -0.404, 0.249], atol=1e-3)


@pytest.mark.parametrize("field,value,match", [
    ("num_humans", -3, "num_humans"),
    ("scenario", "maze", "scenario: unknown scenario 'maze'"),
    ("motion_model", "teleport", "motion_model"),
    ("dt_s", 0.0, "dt_s"),
    ("robot_max_speed_mps", float("nan"), "robot_max_speed_mps"),
    ("crowd", "aggressive=lots", "crowd"),
    ("crowd", "grumpy=1", "crowd"),
    ("personality_space", "martian", "personality_space"),
    ("stop_rate_per_min", -1.0, "stop_rate_per_min"),
    ("inertia_s", -0.5, "inertia_s"),
])
def test_invalid_configuration_names_the_parameter(field, value, match):
    with pytest.raises(CrowdSimError, match=match):
        Simulation(SimConfig(**{field: value}))


def test_non_finite_command_is_rejected_and_the_world_is_untouched():
    sim = Simulation(SimConfig(num_humans=3))
    before = sim.positions.copy()
    for bad in ([np.nan, 0.0], [np.inf, 0.0]):
        with pytest.raises(CrowdSimError, match="non-finite"):
            sim.step(np.array(bad), 0.0)
    with pytest.raises(CrowdSimError):
        sim.step(STILL, float("nan"))
    np.testing.assert_array_equal(sim.positions, before)
    assert sim.step_index == 0


def test_robot_follows_its_body_frame_command_within_its_speed_limit():
    sim = Simulation(SimConfig(num_humans=0))
    start = sim.robot_position.copy()
    sim.step(np.array([10.0, 0.0]), 0.0)  # facing +x: far too fast, scaled to the limit
    np.testing.assert_allclose(sim.robot_position - start, [1.5 * sim.config.dt_s, 0.0])
    sim.step(np.zeros(2), 2.0)
    sim.step(np.array([0.0, 1.0]), 0.0)  # after turning 0.5 rad, body +y points to yaw 0.5 + pi/2
    np.testing.assert_allclose(sim.velocities[-1], [np.cos(0.5 + np.pi / 2), np.sin(0.5 + np.pi / 2)], atol=1e-12)


def test_sensing_sees_what_is_in_range():
    sim = Simulation(SimConfig(scenario="room", num_humans=40, seed=2))
    visible = sim.visible_humans()
    d = np.linalg.norm(sim.positions[:-1] - sim.robot_position, axis=1)
    assert set(visible) == set(np.flatnonzero(d <= sim.config.robot_range_m))
    rays = sim.agent_rays(visible)
    assert rays.shape == (len(visible), 32) and np.all(rays <= sim.config.human_range_m)
    scan = sim.robot_scan()
    assert scan.shape == (181,) and np.all((scan > 0) & (scan <= sim.config.robot_range_m))


def test_an_overflowing_command_is_clipped_to_the_robots_speed_not_turned_into_a_stop():
    sim = Simulation(SimConfig(num_humans=0, seed=0))
    start = sim.robot_position.copy()
    sim.step(np.array([1e308, 1e308]), 0.0)
    assert np.linalg.norm(sim.robot_position - start) == pytest.approx(sim.config.robot_max_speed_mps * sim.config.dt_s)


def test_walkers_space_humans_walk_at_real_walking_speeds():
    sim = Simulation(SimConfig(num_humans=40, seed=2, personality_space="walkers"))
    speeds = np.array([h.expression.parameters[4] for h in sim.humans])
    assert speeds.min() < 1.0 and np.all(speeds >= 0.5)      # the paper's box starts at 1.2 m/s


def test_people_stop_and_stand_a_while_then_walk_on():
    sim = Simulation(SimConfig(num_humans=12, seed=4, stop_rate_per_min=6.0, stop_max_s=8.0))
    standing_steps = np.zeros(12, dtype=int)
    walked_after_standing = np.zeros(12, dtype=bool)
    for _ in range(480):
        was_standing = sim.standing().copy()
        sim.step(STILL, 0.0)
        speed = np.linalg.norm(sim.velocities[:12], axis=1)
        standing_steps += was_standing & (speed < 0.05)
        walked_after_standing |= ~sim.standing() & (standing_steps > 0) & (speed > 0.3)
    assert (standing_steps > 4).sum() >= 8          # most people stood still for more than a second
    assert walked_after_standing.sum() >= 8         # and set off again
    assert sim.standing().mean() < 0.6


def test_without_stops_a_seeded_world_is_the_same_as_before():
    a, b = Simulation(SimConfig(num_humans=6, seed=3)), Simulation(SimConfig(num_humans=6, seed=3, stop_max_s=5.0))
    run(a, 40)
    run(b, 40)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not a.standing().any()


def test_with_inertia_people_reach_their_velocity_gradually():
    instant = Simulation(SimConfig(num_humans=4, seed=6, pref_velocity_jitter_mps=0.0))
    inert = Simulation(SimConfig(num_humans=4, seed=6, pref_velocity_jitter_mps=0.0, inertia_s=0.5))
    gain = 1.0 - np.exp(-0.25 / 0.5)
    assert inert.inertia_gain == pytest.approx(gain) and instant.inertia_gain == 1.0
    run(instant, 1)
    run(inert, 1)
    np.testing.assert_allclose(inert.velocities[:4], gain * instant.velocities[:4], atol=1e-9)   # from rest
    speeds = []
    for _ in range(12):
        run(inert, 1)
        speeds.append(np.linalg.norm(inert.velocities[:4], axis=1))
    speeds = np.array(speeds)
    assert np.all(np.diff(speeds[:4], axis=0) > 0)                         # still speeding up after 1 s
    preferred = np.array([h.expression.parameters[4] for h in inert.humans])
    np.testing.assert_allclose(speeds[-1], preferred, rtol=0.1)            # and then at the preferred speed
