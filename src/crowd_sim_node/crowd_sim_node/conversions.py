"""Simulation state <-> ROS messages (the only place the simulator meets message types)."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from crowd_msgs.msg import (CrowdGroundTruth, HumanGroundTruth, OrcaParameters, Pen, TrackedAgent,
                            TrackedAgentArray)
from geometry_msgs.msg import Point, Quaternion, Twist, Vector3
from nav_msgs.msg import Odometry
from personality_estimator.units import BODY_RADIUS_M
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from .simulation import Simulation

MAP_FRAME = "map"
ROBOT_FRAME = "base_link"
CATEGORY_COLOURS = {  # RGBA
    "aggressive": (0.85, 0.15, 0.15, 1.0),
    "normal": (0.2, 0.7, 0.2, 1.0),
    "shy": (0.2, 0.35, 0.9, 1.0),
    "random": (0.6, 0.6, 0.6, 1.0),
}
ROBOT_COLOUR = (1.0, 0.55, 0.0, 1.0)
PLAYER_COLOUR = (0.9, 0.0, 0.9, 1.0)
PLAYER_FRAME = "player"


def yaw_to_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def twist_from_msg(msg: Twist) -> tuple[np.ndarray, float]:
    """Body-frame linear velocity (2,) m/s and yaw rate rad/s of a cmd_vel."""
    return np.array([msg.linear.x, msg.linear.y]), float(msg.angular.z)


def _header(stamp: Time, frame: str = MAP_FRAME) -> Header:
    return Header(stamp=stamp, frame_id=frame)


def odometry_to_msg(sim: Simulation, stamp: Time) -> Odometry:
    """Robot odometry: pose in map, twist in base_link (REP 105)."""
    msg = Odometry(header=_header(stamp), child_frame_id=ROBOT_FRAME)
    x, y = sim.robot_position
    msg.pose.pose.position = Point(x=float(x), y=float(y), z=0.0)
    msg.pose.pose.orientation = yaw_to_quaternion(sim.robot_yaw)
    vx, vy = sim.velocities[-1]
    cos, sin = math.cos(sim.robot_yaw), math.sin(sim.robot_yaw)
    msg.twist.twist.linear = Vector3(x=float(cos * vx + sin * vy), y=float(-sin * vx + cos * vy), z=0.0)
    msg.twist.twist.angular = Vector3(x=0.0, y=0.0, z=float(sim.robot_yaw_rate))
    return msg


def player_odometry_to_msg(sim: Simulation, stamp: Time) -> Odometry:
    """The player's true pose in map (facing: its direction of motion) and twist in its own frame."""
    i = sim.player_index
    assert i is not None
    msg = Odometry(header=_header(stamp), child_frame_id=PLAYER_FRAME)
    x, y = sim.positions[i]
    yaw = float(sim.facing_yaw[i])
    msg.pose.pose.position = Point(x=float(x), y=float(y), z=0.0)
    msg.pose.pose.orientation = yaw_to_quaternion(yaw)
    vx, vy = sim.velocities[i]
    cos, sin = math.cos(yaw), math.sin(yaw)
    msg.twist.twist.linear = Vector3(x=float(cos * vx + sin * vy), y=float(-sin * vx + cos * vy), z=0.0)
    return msg


def scan_to_msg(sim: Simulation, stamp: Time) -> LaserScan:
    ranges = sim.robot_scan()
    return LaserScan(
        header=_header(stamp, ROBOT_FRAME),
        angle_min=-math.pi / 2, angle_max=math.pi / 2,
        angle_increment=math.pi / (len(ranges) - 1),
        time_increment=0.0, scan_time=sim.config.dt_s,
        range_min=0.0, range_max=float(sim.config.robot_range_m),
        ranges=ranges.astype(np.float32),
    )


def tracked_agents_to_msg(sim: Simulation, stamp: Time) -> TrackedAgentArray:
    """The humans within the robot's range, as a perfect people tracker would report them."""
    agents = []
    for i in sim.visible_humans():
        agent = TrackedAgent(track_id=sim.track_id(int(i)), radius_m=BODY_RADIUS_M)
        x, y = sim.positions[i]
        vx, vy = sim.velocities[i]
        agent.pose.pose.position = Point(x=float(x), y=float(y), z=0.0)
        agent.pose.pose.orientation = yaw_to_quaternion(float(sim.facing_yaw[i]))
        agent.twist.twist.linear = Vector3(x=float(vx), y=float(vy), z=0.0)
        agents.append(agent)
    return TrackedAgentArray(header=_header(stamp), agents=agents)


def _pen(pen: np.ndarray) -> Pen:
    return Pen(p=float(pen[0]), e=float(pen[1]), n=float(pen[2]))


def ground_truth_to_msg(sim: Simulation, stamp: Time) -> CrowdGroundTruth:
    humans = []
    agents = sim.orca_agents
    for i, human in enumerate(sim.humans):
        x = human.expression
        orca = OrcaParameters(
            neighbor_dist_m=float(agents.neighbor_dist_m[i]), max_neighbors=int(agents.max_neighbors[i]),
            time_horizon_s=float(agents.time_horizon_s[i]), time_horizon_obst_s=float(agents.time_horizon_obst_s[i]),
            radius_m=float(agents.radius_m[i]), preferred_speed_mps=float(x.parameters[4]),
            max_speed_mps=float(agents.max_speed_mps[i]))
        humans.append(HumanGroundTruth(
            track_id=int(human.track_id), category=human.category,
            pen_requested=_pen(x.pen_requested), pen_expressed=_pen(x.pen_expressed), orca=orca,
            motion_model=sim.motion_model.name,
            position=Point(x=float(sim.positions[i, 0]), y=float(sim.positions[i, 1]), z=0.0),
            velocity=Vector3(x=float(sim.velocities[i, 0]), y=float(sim.velocities[i, 1]), z=0.0),
            goal=Point(x=float(sim.goals[i, 0]), y=float(sim.goals[i, 1]), z=0.0)))
    return CrowdGroundTruth(header=_header(stamp), step=sim.step_index, scenario=sim.scenario.name, humans=humans)


def _colour(rgba: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _disc(marker_id: int, ns: str, position: np.ndarray, radius: float, rgba: tuple[float, float, float, float],
          stamp: Time) -> Marker:
    m = Marker(header=_header(stamp), ns=ns, id=marker_id, type=Marker.CYLINDER, action=Marker.ADD)
    m.pose.position = Point(x=float(position[0]), y=float(position[1]), z=0.5)
    m.pose.orientation.w = 1.0
    m.scale = Vector3(x=2 * radius, y=2 * radius, z=1.0)
    m.color = _colour(rgba)
    return m


def markers_to_msg(sim: Simulation, stamp: Time, include_walls: bool) -> MarkerArray:
    """Humans coloured by category, the robot, and (when asked) the walls as a line list."""
    markers = [_disc(int(h.track_id), "humans", sim.positions[i], BODY_RADIUS_M, CATEGORY_COLOURS[h.category], stamp)
               for i, h in enumerate(sim.humans)]
    markers.append(_disc(0, "robot", sim.robot_position, sim.config.robot_radius_m, ROBOT_COLOUR, stamp))
    if sim.player_index is not None:
        markers.append(_disc(sim.player_index, "player", sim.positions[sim.player_index], BODY_RADIUS_M, PLAYER_COLOUR,
                             stamp))
    if include_walls:
        walls = Marker(header=_header(stamp), ns="walls", id=0, type=Marker.LINE_LIST, action=Marker.ADD)
        walls.pose.orientation.w = 1.0
        walls.scale.x = 0.05
        walls.color = _colour((0.1, 0.1, 0.1, 1.0))
        walls.points = [Point(x=float(p[0]), y=float(p[1]), z=0.0) for seg in sim.walls.segments for p in seg]
        markers.append(walls)
    return MarkerArray(markers=markers)
