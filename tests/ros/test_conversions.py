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
from active_planner import conversions as planner_conversions  # noqa: E402
from active_planner.planner_io import PlanResult  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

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


def test_planner_diagnostics_carry_every_flag_of_the_step_and_a_stop_carries_none():
    path = np.zeros((11, 2))
    result = PlanResult(1.0, np.array([0.3, -0.2]), np.array([0.3, -0.2]), 0.0, np.zeros(2), 3, np.zeros((4, 2)), path,
                        np.array([2.0, 0.0]), {"goal": 0.5, "collision": 0.25, "active": -0.1}, 0.65,
                        np.zeros((16, 11, 2)), np.zeros(16), 1.0, 4, 2, 10, False, sought_id=7, exploring=False,
                        evaded=True)
    msg = planner_conversions.diagnostics_to_msg(result, Header(frame_id="map"), "active", 16, 0.004, False)
    assert msg.evaded and not msg.exploring and msg.sought_id == 7 and msg.num_humans_considered == 4
    assert msg.cost_total == pytest.approx(0.65) and msg.cost_active == pytest.approx(-0.1)
    stopped = planner_conversions.diagnostics_to_msg(None, Header(frame_id="map"), "active", 16, 0.004, False, True)
    assert not stopped.evaded and stopped.sought_id == -1 and stopped.inputs_late
