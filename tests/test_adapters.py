"""Tracker adapters: the pure conversions of each tracker, then each node in-process."""

from __future__ import annotations

import math

import numpy as np
import pytest
from crowd_adapters.core import (TRACK_ID_LIMIT, UNSET_VARIANCE, ConstantVelocityFilter, HunavAdapterConfig,
                                 HunavAgent, LegTrackerAdapterConfig, NamedPerson, PeopleAdapterConfig,
                                 PosePerson, SpencerAdapterConfig, SpencerTrack, StableIdMap, convert_hunav,
                                 convert_people, convert_pose_only, convert_spencer, facing_yaw, keep_types)
from personality_estimator.errors import ConfigError

IDENTITY: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
UNSET_ORIENTATION: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def _yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def _covariance(yaw_variance: float) -> tuple[float, ...]:
    cov = [0.0] * 36
    cov[0] = cov[7] = 0.04
    cov[35] = yaw_variance
    return tuple(cov)


def _spencer(track_id: int, x: float, *, occluded: bool = False, vx: float = 1.0, yaw: float | None = None) -> SpencerTrack:
    orientation = _yaw_quaternion(yaw) if yaw is not None else IDENTITY
    yaw_variance = 0.1 if yaw is not None else UNSET_VARIANCE + 1  # SPENCER's mark of an unset orientation
    return SpencerTrack(track_id, occluded, x, 2.0, orientation, vx, 0.0, _covariance(yaw_variance),
                        tuple(0.01 * (i % 7 == 0) for i in range(36)))


# --- shared pieces ----------------------------------------------------------------------------

def test_stable_ids_map_uint64_beyond_2_63_without_truncation_or_collision():
    ids = StableIdMap(forget_after_s=60.0)
    keys = [2**64 - 1, 2**63, 2**63 + 1, 5, 2**32 + 5]   # 5 and 2^32 + 5 collide when truncated to uint32
    first = [ids.track_id(k, 0.0) for k in keys]
    assert first == [0, 1, 2, 3, 4]                      # first-seen order
    assert [ids.track_id(k, 1.0) for k in reversed(keys)] == first[::-1]   # stable
    assert all(0 <= i < TRACK_ID_LIMIT for i in first)


def test_stable_ids_forget_unseen_keys_and_never_reuse_a_number():
    ids = StableIdMap(forget_after_s=10.0)
    assert ids.track_id("alice", 0.0) == 0
    assert ids.track_id("bob", 0.0) == 1
    ids.track_id("bob", 8.0)
    ids.forget_unseen(15.0)                              # alice unseen 15 s: forgotten; bob 7 s: kept
    assert len(ids) == 1
    assert ids.track_id("bob", 15.0) == 1
    assert ids.track_id("alice", 15.0) == 2              # back with a new number, not 0 again


def test_keep_types_and_facing_yaw():
    assert keep_types([1, 2, 3, 1], [1]).tolist() == [True, False, False, True]
    assert facing_yaw(_yaw_quaternion(2.0), 1.0, 0.0) == pytest.approx(2.0)       # the tracker's orientation
    assert facing_yaw(UNSET_ORIENTATION, 0.0, -1.0) == pytest.approx(-math.pi / 2)  # unset: direction of motion
    assert facing_yaw(None, 0.01, 0.0) == 0.0                                        # standing still


def test_velocity_filter_follows_a_constant_velocity_walk_exactly():
    velocity = np.array([1.2, -0.4])
    f = ConstantVelocityFilter(alpha=0.5, beta=0.167, max_gap_s=0.5)
    stamps = 3.0 + 0.1 * np.arange(20)
    for k, t in enumerate(stamps):
        position = np.array([[1.0, 2.0]]) + velocity * (t - stamps[0])
        v, ready = f.update(float(t), [7], position)
        if k == 0:
            assert not ready[0] and np.isnan(v).all()     # first sample: held back, no invented zero
        else:
            assert ready[0]
            np.testing.assert_allclose(v[0], velocity, atol=1e-9)


def test_velocity_filter_converges_after_a_turn_and_smooths_noise():
    rng = np.random.default_rng(0)
    f = ConstantVelocityFilter(alpha=0.5, beta=0.167, max_gap_s=0.5)
    dt, position = 0.1, np.zeros(2)
    errors = []
    for k in range(120):
        velocity = np.array([1.0, 0.0]) if k < 40 else np.array([0.0, 1.0])    # a 90 degree turn at k = 40
        position = position + velocity * dt
        v, ready = f.update(k * dt, [1], (position + rng.normal(0, 0.02, 2))[None])
        if ready[0]:
            errors.append(np.linalg.norm(v[0] - velocity))
    differencing_noise_mps = 0.02 * math.sqrt(2) / dt                               # per axis, of (z_k - z_k-1) / dt
    assert np.mean(errors[-40:]) < 0.5 * differencing_noise_mps                     # settled after the turn, smoother than differencing


def test_velocity_filter_restarts_a_track_after_a_gap():
    f = ConstantVelocityFilter(alpha=0.5, beta=0.167, max_gap_s=0.5)
    f.update(0.0, [1, 2], [[0.0, 0.0], [3.0, 3.0]])
    assert f.update(0.1, [1], [[0.1, 0.0]])[1][0]
    _, ready = f.update(1.0, [1], [[5.0, 0.0]])         # 0.9 s unseen: a restart, not a 54 m/s jump
    assert not ready[0]
    assert len(f) == 1                                   # track 2, gone longer than the gap, is dropped
    v, ready = f.update(1.1, [1], [[5.2, 0.0]])
    assert ready[0] and v[0] == pytest.approx([2.0, 0.0])
    with pytest.raises(ValueError):
        f.update(1.1, [1], [[5.2, 0.0]])                 # a stamp must move forward


# --- SPENCER ----------------------------------------------------------------------------------

def test_spencer_conversion_maps_ids_and_drops_or_keeps_occluded_tracks():
    tracks = [_spencer(2**64 - 1, 1.0, yaw=0.3), _spencer(2**63 + 12, 2.0, occluded=True), _spencer(12, 3.0, vx=-1.0)]
    ids = StableIdMap(60.0)
    dropped = convert_spencer(tracks, ids, 0.0, SpencerAdapterConfig())
    assert dropped.problems == []
    assert [(a.track_id, a.x_m) for a in dropped.agents] == [(0, 1.0), (1, 3.0)]   # the occluded one dropped
    a, b = dropped.agents
    assert a.yaw_rad == pytest.approx(0.3)                                         # orientation set: used
    assert b.yaw_rad == pytest.approx(math.pi)                                     # variance "unset": heading of motion
    assert a.pose_covariance == tracks[0].pose_covariance and a.twist_covariance == tracks[0].twist_covariance
    assert (a.vx_mps, a.vy_mps, a.radius_m) == (1.0, 0.0, 0.3)

    kept = convert_spencer(tracks, ids, 0.1, SpencerAdapterConfig(keep_occluded=True))
    assert [a.track_id for a in kept.agents] == [0, 2, 1]                          # same ids as before, a new one for 2^63 + 12


def test_spencer_conversion_drops_non_finite_and_repeated_tracks_and_names_them():
    tracks = [_spencer(1, math.nan), _spencer(2, 1.0, vx=math.inf), _spencer(3, 1.0), _spencer(3, 4.0)]
    out = convert_spencer(tracks, StableIdMap(60.0), 0.0, SpencerAdapterConfig())
    assert [(a.track_id, a.x_m) for a in out.agents] == [(0, 1.0)]
    assert len(out.problems) == 3 and "track 1" in out.problems[0] and "repeated" in out.problems[2]


# --- HuNavSim ---------------------------------------------------------------------------------

def test_hunav_conversion_keeps_persons_only():
    agents = [
        HunavAgent(0, 2, 0.0, 0.0, 0.0, 0.5, 0.0, 0.3),          # the robot
        HunavAgent(1, 1, 1.0, 2.0, 0.5, 0.8, 0.1, 0.35),
        HunavAgent(2, 3, 4.0, 4.0, 0.0, 0.0, 0.0, 0.3),          # OTHER
        HunavAgent(3, 1, 5.0, 6.0, math.nan, 0.0, -1.0, 0.0),    # yaw NaN, no radius
        HunavAgent(4, 1, math.nan, 6.0, 0.0, 0.0, 0.0, 0.3),     # position NaN
        HunavAgent(-1, 1, 5.0, 6.0, 0.0, 0.0, 0.0, 0.3),         # negative id
    ]
    out = convert_hunav(agents, HunavAdapterConfig())
    assert [a.track_id for a in out.agents] == [1, 3]
    first, second = out.agents
    assert (first.x_m, first.y_m, first.yaw_rad, first.vx_mps, first.vy_mps) == (1.0, 2.0, 0.5, 0.8, 0.1)
    assert first.radius_m == 0.35
    assert second.yaw_rad == pytest.approx(-math.pi / 2) and second.radius_m == 0.3
    assert len(out.problems) == 2


# --- pose-only trackers (leg_tracker) ---------------------------------------------------------

def test_pose_only_conversion_gives_the_filter_velocity_of_a_constant_walk():
    config = LegTrackerAdapterConfig()
    f = ConstantVelocityFilter(config.filter_alpha, config.filter_beta, config.max_gap_s)
    frames = [[PosePerson(4, 0.8 * k * 0.1, 1.0, UNSET_ORIENTATION), PosePerson(9, 3.0, -0.5 * k * 0.1, IDENTITY)]
              for k in range(5)]
    first = convert_pose_only(frames[0], f, 0.0, config)
    assert first.agents == [] and first.problems == []        # first samples held back
    for k in range(1, 5):
        out = convert_pose_only(frames[k], f, 0.1 * k, config)
        walker, other = out.agents
        assert (walker.track_id, other.track_id) == (4, 9)
        assert (walker.vx_mps, walker.vy_mps) == pytest.approx((0.8, 0.0))
        assert (other.vx_mps, other.vy_mps) == pytest.approx((0.0, -0.5))
        assert walker.yaw_rad == pytest.approx(0.0) and other.yaw_rad == pytest.approx(0.0)  # identity = facing +x


def test_pose_only_conversion_refuses_repeats_and_restarts_when_time_goes_back():
    config = LegTrackerAdapterConfig()
    f = ConstantVelocityFilter(config.filter_alpha, config.filter_beta, config.max_gap_s)
    convert_pose_only([PosePerson(1, 0.0, 0.0, IDENTITY)], f, 10.0, config)
    with pytest.raises(ValueError, match="repeated"):
        convert_pose_only([PosePerson(1, 0.1, 0.0, IDENTITY)], f, 10.0, config)
    bad = convert_pose_only([PosePerson(1, 0.1, 0.0, IDENTITY), PosePerson(2, math.nan, 0.0, IDENTITY),
                             PosePerson(1, 0.2, 0.0, IDENTITY)], f, 10.1, config)
    assert [a.track_id for a in bad.agents] == [1] and len(bad.problems) == 2
    back = convert_pose_only([PosePerson(1, 0.0, 0.0, IDENTITY)], f, 2.0, config)
    assert back.agents == [] and "time went back" in back.problems[0]


# --- people_msgs ------------------------------------------------------------------------------

def test_people_conversion_maps_names_to_stable_ids():
    config = PeopleAdapterConfig(min_reliability=0.5)
    ids = StableIdMap(config.forget_ids_after_s)
    first = convert_people([NamedPerson("Person 7", 1.0, 2.0, 0.5, 0.0, 0.9), NamedPerson("anna", 0.0, 0.0, 0.0, 0.0, 0.8)],
                           ids, 0.0, config)
    second = convert_people([NamedPerson("anna", 0.1, 0.0, 1.0, 0.0, 0.8), NamedPerson("", 0.0, 0.0, 0.0, 0.0, 1.0),
                             NamedPerson("ghost", 0.0, 0.0, 0.0, 0.0, 0.1), NamedPerson("bo", math.nan, 0.0, 0.0, 0.0, 1.0),
                             NamedPerson("Person 7", 1.05, 2.0, 0.5, 0.0, 0.9)], ids, 0.1, config)
    assert [(a.track_id, a.x_m) for a in first.agents] == [(0, 1.0), (1, 0.0)]
    assert [(a.track_id, a.x_m) for a in second.agents] == [(1, 0.1), (0, 1.05)]   # same names, same ids; ghost unreliable
    assert second.agents[0].vx_mps == 1.0 and second.agents[0].yaw_rad == 0.0
    assert len(second.problems) == 2                                               # the empty name and the NaN


@pytest.mark.parametrize("config", [
    lambda: LegTrackerAdapterConfig(filter_alpha=0.5, filter_beta=3.5),
    lambda: LegTrackerAdapterConfig(max_gap_s=0.0),
    lambda: SpencerAdapterConfig(radius_m=0.0),
    lambda: PeopleAdapterConfig(forget_ids_after_s=-1.0),
    lambda: HunavAdapterConfig(input_topic=""),
])
def test_configs_refuse_invalid_values(config):
    with pytest.raises(ConfigError):
        config().validate()


# --- nodes in-process -------------------------------------------------------------------------

def _stamp(msg, seconds: float, frame: str = "map"):
    msg.header.frame_id = frame
    msg.header.stamp.sec = int(seconds)
    msg.header.stamp.nanosec = int(round((seconds % 1) * 1e9))
    return msg


def _run(ros, node_class, input_type, messages, expected: int, **params):
    """Publish `messages` to a fresh adapter node; the TrackedAgentArrays it sent (at least `expected`)."""
    from crowd_msgs.msg import TrackedAgentArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from ros_helpers import spin_until

    ros(**params)
    adapter = node_class()
    peer = Node("peer")
    received: list = []
    peer.create_subscription(TrackedAgentArray, "tracked_agents", received.append, 10)
    publisher = peer.create_publisher(input_type, adapter.config.input_topic, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(adapter)
    executor.add_node(peer)
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0 and
                          adapter.publisher.get_subscription_count() > 0)
        for msg in messages:
            publisher.publish(msg)
            spin_until(executor, lambda: False, timeout_s=0.05)   # keep their order, as a tracker's rate would
        assert spin_until(executor, lambda: len(received) >= expected)
        spin_until(executor, lambda: False, timeout_s=0.3)        # nothing more should come
        assert executor.context.ok()
        return received
    finally:
        executor.shutdown()
        adapter.destroy_node()
        peer.destroy_node()


@pytest.mark.ros
def test_spencer_adapter_node_maps_ids_keeps_frame_and_survives_bad_tracks(ros):
    from crowd_adapters.spencer_node import SpencerAdapterNode
    from spencer_tracking_msgs.msg import TrackedPerson, TrackedPersons

    def tracks(seconds: float, *entries: tuple[int, bool, float]):
        msg = _stamp(TrackedPersons(), seconds, frame="odom")
        for track_id, occluded, x in entries:
            t = TrackedPerson(track_id=track_id, is_occluded=occluded)
            t.pose.pose.position.x, t.twist.twist.linear.x = x, 0.9
            t.pose.pose.orientation.w = 1.0
            msg.tracks.append(t)
        return msg

    messages = [
        tracks(1.0, (2**64 - 1, False, 1.0), (2**63, True, 2.0), (5, False, 3.0)),
        _stamp(TrackedPersons(), 1.1, frame=""),                                  # no frame: refused
        tracks(1.2, (5, False, math.nan), (2**64 - 1, False, 1.2), (2**63, False, 2.2)),
    ]
    out = _run(ros, SpencerAdapterNode, TrackedPersons, messages, expected=2)
    assert len(out) == 2
    assert out[0].header.frame_id == "odom" and out[0].header.stamp.sec == 1
    assert [a.track_id for a in out[0].agents] == [0, 1]                          # 2^64 - 1 -> 0, 5 -> 1; occluded dropped
    assert [a.pose.pose.position.x for a in out[0].agents] == [1.0, 3.0]
    assert out[0].agents[0].twist.twist.linear.x == 0.9
    assert [a.track_id for a in out[1].agents] == [0, 2]                          # NaN track dropped, 2^63 seen: new id


@pytest.mark.ros
def test_spencer_adapter_node_keeps_occluded_tracks_when_asked(ros):
    from crowd_adapters.spencer_node import SpencerAdapterNode
    from spencer_tracking_msgs.msg import TrackedPerson, TrackedPersons

    msg = _stamp(TrackedPersons(), 2.0)
    msg.tracks = [TrackedPerson(track_id=3, is_occluded=True), TrackedPerson(track_id=2**63 + 3)]
    out = _run(ros, SpencerAdapterNode, TrackedPersons, [msg], expected=1, keep_occluded=True)
    assert [a.track_id for a in out[0].agents] == [0, 1]


@pytest.mark.ros
def test_hunav_adapter_node_publishes_persons_only(ros):
    from crowd_adapters.hunav_node import HunavAdapterNode
    from hunav_msgs.msg import Agent, Agents

    msg = _stamp(Agents(), 3.5)
    for agent_id, agent_type in ((0, Agent.ROBOT), (1, Agent.PERSON), (2, Agent.OTHER), (3, Agent.PERSON)):
        agent = Agent(id=agent_id, type=agent_type, yaw=0.25, radius=0.4)
        agent.position.position.x = float(agent_id)
        agent.velocity.linear.x, agent.velocity.linear.y = 0.6, -0.2
        msg.agents.append(agent)
    out = _run(ros, HunavAdapterNode, Agents, [msg], expected=1)
    assert len(out) == 1
    assert [a.track_id for a in out[0].agents] == [1, 3]
    first = out[0].agents[0]
    assert (first.pose.pose.position.x, first.radius_m) == (1.0, pytest.approx(0.4))
    assert (first.twist.twist.linear.x, first.twist.twist.linear.y) == pytest.approx((0.6, -0.2))
    assert 2 * math.atan2(first.pose.pose.orientation.z, first.pose.pose.orientation.w) == pytest.approx(0.25)


@pytest.mark.ros
def test_leg_tracker_adapter_node_gives_filter_velocities(ros):
    from crowd_adapters.leg_tracker_node import LegTrackerAdapterNode
    from leg_tracker.msg import Person, PersonArray

    def people(k: int):
        msg = _stamp(PersonArray(), 10.0 + 0.1 * k)
        person = Person(id=11)
        person.pose.position.x, person.pose.position.y = 1.0 + 0.12 * k, 2.0 + 0.05 * k   # 1.2, 0.5 m/s
        # leg_tracker's orientation is its own heading estimate; kept as the facing
        person.pose.orientation.z, person.pose.orientation.w = math.sin(0.2), math.cos(0.2)
        msg.people.append(person)
        return msg

    messages = [people(0), people(1), people(1), people(2)]                     # a repeated stamp: refused
    out = _run(ros, LegTrackerAdapterNode, PersonArray, messages, expected=3)
    assert len(out) == 3
    assert out[0].agents == []                                                  # first sample held back
    for msg in out[1:]:
        (agent,) = msg.agents
        assert agent.track_id == 11
        assert (agent.twist.twist.linear.x, agent.twist.twist.linear.y) == pytest.approx((1.2, 0.5))
        assert 2 * math.atan2(agent.pose.pose.orientation.z, agent.pose.pose.orientation.w) == pytest.approx(0.4)


@pytest.mark.ros
def test_people_adapter_node_maps_names_to_stable_ids(ros):
    from crowd_adapters.people_node import PeopleAdapterNode
    from people_msgs.msg import People, Person

    def people(seconds: float, *names: str):
        msg = _stamp(People(), seconds)
        for i, name in enumerate(names):
            msg.people.append(Person(name=name, reliability=1.0))
            msg.people[-1].position.x = float(i)
            msg.people[-1].velocity.y = 0.7
        return msg

    out = _run(ros, PeopleAdapterNode, People, [people(0.0, "b", "a"), people(0.1, "a", "", "c", "b")], expected=2)
    assert [a.track_id for a in out[0].agents] == [0, 1]
    assert [a.track_id for a in out[1].agents] == [1, 2, 0]                     # empty name dropped
    assert out[1].agents[0].twist.twist.linear.y == pytest.approx(0.7)


@pytest.mark.ros
def test_adapter_nodes_refuse_invalid_parameters_by_name(ros):
    from crowd_adapters.leg_tracker_node import LegTrackerAdapterNode

    ros(filter_alpha=1.5)
    with pytest.raises(ConfigError, match="filter_alpha"):
        LegTrackerAdapterNode()


@pytest.mark.ros
def test_estimator_updates_beliefs_from_an_adapters_output(ros):
    from crowd_adapters.leg_tracker_node import LegTrackerAdapterNode
    from crowd_msgs.msg import PersonalityBeliefArray
    from leg_tracker.msg import Person, PersonArray
    from personality_estimator.estimator_node import EstimatorNode
    from personality_estimator.units import T_H
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from ros_helpers import spin_until

    ros()
    adapter, estimator, peer = LegTrackerAdapterNode(), EstimatorNode(), Node("peer")
    beliefs: list = []
    peer.create_subscription(PersonalityBeliefArray, "personality/beliefs", beliefs.append, 10)
    publisher = peer.create_publisher(PersonArray, adapter.config.input_topic, 10)
    executor = SingleThreadedExecutor()
    for node in (adapter, estimator, peer):
        executor.add_node(node)
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0 and
                          estimator.count_publishers("personality/beliefs") > 0)
        for k in range(8 + T_H):   # T_H more: a person is scored once their whole history is observed
            msg = _stamp(PersonArray(), 0.25 * (k + 1))
            msg.people = [Person(id=i) for i in (3, 8)]
            for i, person in enumerate(msg.people):
                person.pose.position.x, person.pose.position.y = 1.0 + 0.3 * k, 2.0 * i
            publisher.publish(msg)
            spin_until(executor, lambda: False, timeout_s=0.05)
        assert spin_until(executor, lambda: len(beliefs) >= 7 + T_H)   # the first message held every person back
        assert {b.track_id for b in beliefs[-1].beliefs} == {3, 8}
        assert all(b.num_updates > 0 for b in beliefs[-1].beliefs)
    finally:
        executor.shutdown()
        for node in (adapter, estimator, peer):
            node.destroy_node()
