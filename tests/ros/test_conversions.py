"""Messages <-> core records round-trip (the nodes and the replay rely on them)."""

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("crowd_msgs.msg", reason="the workspace is not built and sourced (make test)")
from builtin_interfaces.msg import Time  # noqa: E402
from crowd_sim_node import conversions as sim_conversions  # noqa: E402
from crowd_sim_node.simulation import SimConfig, Simulation  # noqa: E402
from personality_estimator import conversions  # noqa: E402
from personality_estimator.estimator import BeliefReport  # noqa: E402

pytestmark = pytest.mark.ros


def test_beliefs_round_trip_and_an_empty_array_reads_as_empty():
    rng = np.random.default_rng(0)
    probabilities = rng.dirichlet(np.ones(4), size=3)
    report = BeliefReport(2.5, np.array([4, 7, 9]), probabilities, rng.normal(size=(3, 3)), rng.uniform(0, 1, 3),
                          np.array([1, 2, 3]), np.ones(3, dtype=bool))
    stamp, ids, probs, pen, entropy = conversions.beliefs_from_msg(conversions.beliefs_to_msg(report, Time(sec=2, nanosec=500_000_000)))
    assert stamp == 2.5 and ids.tolist() == [4, 7, 9]
    np.testing.assert_allclose(probs, probabilities, atol=1e-7)
    np.testing.assert_allclose(pen, report.expected_pen)
    np.testing.assert_allclose(entropy, report.entropy_nats)
    empty = BeliefReport(3.0, np.zeros(0, dtype=np.int64), np.zeros((0, 4)), np.zeros((0, 3)), np.zeros(0),
                         np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool))
    _, ids, probs, pen, entropy = conversions.beliefs_from_msg(conversions.beliefs_to_msg(empty, Time(sec=3)))
    assert ids.shape == (0,) and probs.shape[0] == 0 and pen.shape == (0, 3) and entropy.shape == (0,)


def test_the_simulators_tracks_and_odometry_read_back_as_the_world_state():
    sim = Simulation(SimConfig(num_humans=8, seed=3))
    for _ in range(3):
        sim.step(np.array([0.4, 0.1]), 0.3)
    stamp = conversions.stamp_from_seconds(sim.time_s)
    obs = conversions.observation_from_msgs(sim_conversions.tracked_agents_to_msg(sim, stamp),
                                            sim_conversions.odometry_to_msg(sim, stamp))
    visible = sim.visible_humans()
    assert obs.stamp_s == pytest.approx(sim.time_s)
    assert obs.ids.tolist() == [sim.humans[i].track_id for i in visible]
    np.testing.assert_allclose(obs.positions, sim.positions[visible])
    np.testing.assert_allclose(obs.velocities, sim.velocities[visible])
    np.testing.assert_allclose(obs.robot_position, sim.robot_position)
    np.testing.assert_allclose(obs.robot_velocity, sim.velocities[-1], atol=1e-12)  # body frame -> map frame
