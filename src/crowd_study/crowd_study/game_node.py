"""game_node: the user study's game as a ROS 2 node (a thin adapter over game.py, bot.py, web.py).

Serves the player's page and the experimenter's page on 127.0.0.1 (`web.py`), turns the
page's held keys into the player's velocity (`keys.key_velocity`) on ``player/cmd_vel``
(geometry_msgs/TwistStamped, map frame), or, with ``player: bot``, answers every step of a
lock-step simulator with a bot's keys. Each simulator step (``crowd/ground_truth``,
``robot/odom`` and ``player/odom`` of one stamp) advances the game's phases, targets and
counters; the session file is written at the start, at every phase change and at the end.
"""

from __future__ import annotations

import datetime
import threading
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from crowd_msgs.msg import CrowdGroundTruth, PersonalityBeliefArray, PersonalityGrid
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from personality_estimator import personality
from crowd_wiring import topics
from crowd_wiring.config import param, parameter_defaults
from personality_estimator.conversions import beliefs_from_msg, robot_from_odometry, stamp_to_seconds
from crowd_wiring.node_main import run_node
from crowd_wiring.ros_params import declare_config, refuse_unknown_parameters
from personality_estimator.scenarios import SCENARIOS, make_scenario
from personality_estimator.units import BODY_RADIUS_M, DT_S
from rclpy.node import Node
from std_msgs.msg import Header

from .bot import Bot
from .game import Game, GameConfig, GameError
from .keys import KeyState, key_velocity
from .session import Participant, SessionError, parse_participant, write_session
from .web import WebServer

STATE_QOS = topics.profile(topics.Qos.STATE)
LATCHED_QOS = topics.profile(topics.Qos.LATCHED)
PLAYERS = ("keys", "bot")
MAP_FRAME = "map"
ROBOT_RADIUS_M = BODY_RADIUS_M   # the simulator's default robot body, for the bot's ORCA (bodies, not personal space)


@dataclass(frozen=True)
class GameNodeConfig:
    """Who plays, where the pages are served and where the session is written."""

    port: int = param(8080, "TCP port of the pages on 127.0.0.1 (0: any free port, logged)")
    player: str = param("keys", "who drives the player: 'keys' (a person at the page) or 'bot' (a synthetic participant; needs a lock-step simulator waiting for player/cmd_vel)")
    bot_pen: tuple[float, ...] = param((0.0, 0.0, 0.0), "player 'bot': the P, E, N the bot walks with")
    participant_id: str = param("", "the participant's id (the start page's entry)")
    group: str = param("", "the participant's group label (for Mann-Whitney U between groups)")
    self_report: tuple[float, ...] = param((0.0, 0.0, 0.0), "self-reported P, E, N on the model's PEN scale (a bot's: its own PEN)")
    session_file: str = param("", "the session file to write (empty: none)")
    show_belief_to_player: bool = param(False, "show the estimator's belief about the player on the player's page too (otherwise only the experimenter's page has it)")
    scenario: str = param("room", "the simulator's world (its walls and free space for the target areas)")
    num_humans: int = param(10, "the simulator's crowd size N: the player's track id")

    def validate(self) -> None:
        if self.player not in PLAYERS:
            raise GameError(f"player: {self.player!r} is not one of {', '.join(PLAYERS)}")
        if not 0 <= self.port <= 65535:
            raise GameError(f"port: must be in 0..65535, got {self.port}")
        for name in ("bot_pen", "self_report"):
            values = getattr(self, name)
            if len(values) != 3 or not np.all(np.isfinite(values)):
                raise GameError(f"{name}: expected 3 finite numbers (P, E, N), got {list(values)}")
        if self.scenario not in SCENARIOS:
            raise GameError(f"scenario: {self.scenario!r} is not a simulation world ({', '.join(SCENARIOS)})")
        if self.num_humans < 0:
            raise GameError(f"num_humans: must be >= 0, got {self.num_humans}")


PARAMETERS = parameter_defaults(GameNodeConfig, GameConfig)


class GameNode(Node):
    def __init__(self) -> None:
        super().__init__("game_node")
        self.settings = declare_config(self, GameNodeConfig())
        self.rules = declare_config(self, GameConfig())
        refuse_unknown_parameters(self)
        s = self.settings
        try:
            self.participant: Participant = parse_participant(
                {"participant_id": s.participant_id, "group": s.group,
                 "p": s.self_report[0], "e": s.self_report[1], "n": s.self_report[2]})
        except SessionError as err:
            raise GameError(str(err)) from None
        scenario = make_scenario(s.scenario)
        self.game = Game(self.rules, scenario)
        self.walls = [[[float(v) for v in p] for p in seg] for seg in scenario.walls.segments]
        self.player_id = s.num_humans
        self.bot = Bot(np.array(s.bot_pen), self.rules.player_speed_mps, scenario, DT_S) if s.player == "bot" else None
        self.lock = threading.Lock()
        self.held = KeyState()
        self.pending: dict[int, dict[str, Any]] = {}   # stamp ns -> the messages of one step so far
        self.snapshot: dict[str, Any] = {}
        self.belief: dict[str, Any] | None = None
        self.grid: np.ndarray | None = None
        self.last_stamp = None
        self.started_utc = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        self.create_subscription(CrowdGroundTruth, topics.GROUND_TRUTH, lambda m: self.on_part("truth", m), STATE_QOS)
        self.create_subscription(Odometry, topics.ODOMETRY, lambda m: self.on_part("robot", m), STATE_QOS)
        self.create_subscription(Odometry, topics.PLAYER_ODOM, lambda m: self.on_part("player", m), STATE_QOS)
        self.create_subscription(PersonalityBeliefArray, topics.BELIEFS, self.on_beliefs, STATE_QOS)
        self.create_subscription(PersonalityGrid, topics.GRID, self.on_grid, LATCHED_QOS)
        self.cmd_pub = self.create_publisher(TwistStamped, topics.PLAYER_CMD_VEL, STATE_QOS)
        self.write_session()
        self.web = WebServer(self, s.port)
        self.get_logger().info(f"game on {self.web.url} (experimenter: {self.web.url}experimenter); player={s.player} "
                               f"participant={self.participant.participant_id} phases="
                               + ", ".join(f"{p.name} {p.start_s:g}-{p.end_s:g} s" for p in self.game.phases))

    # ---- the simulator's steps ------------------------------------------------------------
    def on_part(self, part: str, msg: Any) -> None:
        stamp = msg.header.stamp
        key = stamp.sec * 1_000_000_000 + stamp.nanosec
        parts = self.pending.setdefault(key, {})
        parts[part] = msg
        if len(parts) == 3:
            del self.pending[key]
            for old in [k for k in self.pending if k < key]:   # a step that never completed
                del self.pending[old]
            self.on_step(stamp, parts["truth"], parts["robot"], parts["player"])

    def on_step(self, stamp: Any, truth: CrowdGroundTruth, robot: Odometry, player: Odometry) -> None:
        t = stamp_to_seconds(stamp)
        ids = np.array([h.track_id for h in truth.humans], dtype=np.int64)
        crowd = np.array([[h.position.x, h.position.y] for h in truth.humans]).reshape(-1, 2)
        crowd_v = np.array([[h.velocity.x, h.velocity.y] for h in truth.humans]).reshape(-1, 2)
        _, robot_p, robot_v, robot_yaw = robot_from_odometry(robot)
        _, player_p, player_v, _ = robot_from_odometry(player)
        phase_before = self.game.phase()
        was_finished = self.game.finished
        with self.lock:
            self.game.update(t, player_p, ids, crowd, robot_p)
            if self.bot is not None:
                seen = ids == self.game.highlighted if self.game.highlighted is not None else np.zeros(len(ids), bool)
                probe = crowd[seen][0] if seen.any() else None
                self.held = self.bot.keys(player_p, player_v, self.game.target, probe,
                                          np.concatenate([crowd, robot_p[None]]), np.concatenate([crowd_v, robot_v[None]]),
                                          np.append(np.full(len(ids), BODY_RADIUS_M), ROBOT_RADIUS_M))
            self.last_stamp = stamp
            self.snapshot = {
                "crowd": [[int(i), float(x), float(y)] for i, (x, y) in zip(ids, crowd)],
                "robot": [float(robot_p[0]), float(robot_p[1]), float(robot_yaw)],
                "player": [float(player_p[0]), float(player_p[1])],
            }
        self.publish_keys(stamp)
        if self.game.phase() is not phase_before or (self.game.finished and not was_finished):
            self.write_session()

    def publish_keys(self, stamp: Any) -> None:
        """The held keys as the player's velocity, stamped with the step they answer."""
        with self.lock:
            velocity = key_velocity(self.held, self.rules.player_speed_mps)
        msg = TwistStamped(header=Header(stamp=stamp, frame_id=MAP_FRAME))
        msg.twist.linear.x, msg.twist.linear.y = float(velocity[0]), float(velocity[1])
        self.cmd_pub.publish(msg)

    def on_grid(self, msg: PersonalityGrid) -> None:
        self.grid = np.array([[p.p, p.e, p.n] for p in msg.personalities])

    def on_beliefs(self, msg: PersonalityBeliefArray) -> None:
        _, ids, probabilities, pen, entropy = beliefs_from_msg(msg)
        rows = np.flatnonzero(ids == self.player_id)
        if not len(rows):
            return
        row = int(rows[0])
        belief = {"expected_pen": [float(v) for v in pen[row]], "entropy_nats": float(entropy[row]),
                  "num_updates": int(msg.beliefs[row].num_updates),
                  "category": personality.CATEGORY_NAMES[int(personality.classify(pen[row]))],
                  "probabilities": [float(p) for p in probabilities[row]]}
        with self.lock:
            self.belief = belief

    # ---- the web server's backend ---------------------------------------------------------
    def state(self, experimenter: bool) -> dict[str, Any]:
        with self.lock:
            state = {**self.game.state(), **self.snapshot, "walls": self.walls, "player_id": self.player_id,
                     "participant_id": self.participant.participant_id, "player_driver": self.settings.player,
                     "keys": self.held.as_dict(), "body_radius_m": BODY_RADIUS_M}
            if experimenter or self.settings.show_belief_to_player:
                state["belief"] = self.belief
            if experimenter:
                state["self_report"] = list(self.participant.self_report)
                state["group"] = self.participant.group
                state["grid"] = None if self.grid is None else self.grid.tolist()
        return state

    def start(self, form: Any) -> dict[str, Any]:
        raise SessionError(f"start: participant {self.participant.participant_id!r} is playing; the form is for a new session")

    def keys(self, keys: KeyState) -> None:
        if self.bot is not None:
            raise SessionError("keys: a bot plays this session")
        with self.lock:
            self.held = keys
            stamp = self.last_stamp
        if stamp is not None:   # at once, so the next step has it however the steps fall
            self.publish_keys(stamp)

    # ---- the session file -----------------------------------------------------------------
    def write_session(self) -> None:
        if not self.settings.session_file:
            return
        s = self.settings
        with self.lock:
            data = {**self.participant.as_dict(), "player_track_id": self.player_id, "player": s.player,
                    **({"bot_pen": list(s.bot_pen)} if s.player == "bot" else {}),
                    "started_utc": self.started_utc, "time_s": self.game.time_s, "finished": self.game.finished,
                    "game": asdict(self.rules), **self.game.summary()}
        write_session(Path(s.session_file), data)

    def close(self) -> None:
        self.web.close()
        self.write_session()


def main(args: list[str] | None = None) -> None:
    run_node(GameNode, "game_node", fatal=(GameError, ValueError, OSError), on_exit=GameNode.close, args=args)


if __name__ == "__main__":
    main()
