"""Tracker messages -> the core's plain records, and agents -> crowd_msgs/TrackedAgentArray.

The only place the adapters meet message types. The readers touch attributes only, so they
take rclpy messages and messages decoded from a bag alike.
"""

from __future__ import annotations

import math
from typing import Any

from crowd_msgs.msg import TrackedAgent, TrackedAgentArray
from geometry_msgs.msg import Point, Quaternion, Vector3
from std_msgs.msg import Header

from .core import Agent, HunavAgent, NamedPerson, PosePerson, SpencerTrack


def stamp_to_seconds(stamp: Any) -> float:
    return float(stamp.sec + stamp.nanosec * 1e-9)


def _quaternion(q: Any) -> tuple[float, float, float, float]:
    return (q.x, q.y, q.z, q.w)


def spencer_tracks(msg: Any) -> list[SpencerTrack]:
    """The tracks of a spencer_tracking_msgs/TrackedPersons."""
    return [SpencerTrack(t.track_id, t.is_occluded, t.pose.pose.position.x, t.pose.pose.position.y,
                         _quaternion(t.pose.pose.orientation), t.twist.twist.linear.x, t.twist.twist.linear.y,
                         tuple(float(c) for c in t.pose.covariance), tuple(float(c) for c in t.twist.covariance))
            for t in msg.tracks]


def hunav_agents(msg: Any) -> list[HunavAgent]:
    """The agents of a hunav_msgs/Agents."""
    return [HunavAgent(a.id, a.type, a.position.position.x, a.position.position.y, a.yaw,
                       a.velocity.linear.x, a.velocity.linear.y, a.radius)
            for a in msg.agents]


def pose_people(msg: Any) -> list[PosePerson]:
    """The people of a leg_tracker/PersonArray."""
    return [PosePerson(p.id, p.pose.position.x, p.pose.position.y, _quaternion(p.pose.orientation))
            for p in msg.people]


def named_people(msg: Any) -> list[NamedPerson]:
    """The people of a people_msgs/People."""
    return [NamedPerson(p.name, p.position.x, p.position.y, p.velocity.x, p.velocity.y, p.reliability)
            for p in msg.people]


def agents_to_msg(header: Header, agents: list[Agent]) -> TrackedAgentArray:
    """A TrackedAgentArray with the input's header (its stamp and frame) and `agents`."""
    out = []
    for a in agents:
        agent = TrackedAgent(track_id=a.track_id, radius_m=a.radius_m)
        agent.pose.pose.position = Point(x=a.x_m, y=a.y_m, z=0.0)
        agent.pose.pose.orientation = Quaternion(z=math.sin(0.5 * a.yaw_rad), w=math.cos(0.5 * a.yaw_rad))
        agent.pose.covariance = list(a.pose_covariance)
        agent.twist.twist.linear = Vector3(x=a.vx_mps, y=a.vy_mps, z=0.0)
        agent.twist.covariance = list(a.twist_covariance)
        out.append(agent)
    return TrackedAgentArray(header=Header(stamp=header.stamp, frame_id=header.frame_id), agents=out)
