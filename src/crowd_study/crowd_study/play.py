"""game: run one session of the user study's game (``make game``).

    python -m crowd_study.play [--port 8080] [--robot active|comfort] [--out sessions]
        [--participant ID --pen P E N [--group G]] [--humans 10] [--seed 0] [--set node.param=value]...

Without ``--participant`` it serves the start page on http://127.0.0.1:PORT/ and waits: the
participant enters an id, a group and the self-reported P, E, N, then the graph
(``config/game.yaml``: the simulator in real time with the player, the estimator, the
planner, the game node, the recorder) starts and the same address shows the game. The
session lands in ``<out>/<participant>-<time>/``: ``bag/``, ``session.yaml``, ``run.yaml``,
``params.yaml``, ``logs/``. ``crowd_study.bots`` runs synthetic participants through the same.
"""

from __future__ import annotations

import argparse
import datetime
import math
import sys
import threading
from pathlib import Path
from typing import Any, Sequence

import yaml
from crowd_tools import orchestrate, orchestrate_config, provenance
from crowd_wiring.config import replace_checked

from .game import GameConfig, GameError
from .keys import KeyState
from .session import SESSION_FILE, Participant, SessionError, parse_participant, read_session, write_session
from .web import WebServer

GAME_CONFIG = Path(__file__).resolve().parents[3] / "config" / "game.yaml"
ROBOT_MODES = ("active", "comfort")
DT_KEY = "dt_s"


class Lobby:
    """The web backend before a session: the start form, nothing else."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.participant: Participant | None = None

    def state(self, experimenter: bool) -> dict[str, Any]:
        return {"phase": "lobby"}

    def start(self, form: Any) -> dict[str, Any]:
        participant = parse_participant(form)
        if self.entered.is_set():
            raise SessionError("start: a participant has already been entered; the game is starting")
        self.participant = participant
        self.entered.set()
        return {"ok": True, "participant_id": participant.participant_id}

    def keys(self, keys: KeyState) -> None:
        raise SessionError("keys: no session is running yet")


def wait_for_participant(port: int, say: Any = print) -> Participant:
    """Serve the start page until a participant is entered."""
    lobby = Lobby()
    server = WebServer(lobby, port)
    say(f"game: open {server.url} and enter the participant (experimenter's page: {server.url}experimenter)")
    try:
        while not lobby.entered.wait(0.5):
            pass
    finally:
        server.close()
    assert lobby.participant is not None
    return lobby.participant


def session_sets(participant: Participant, robot: str, humans: int, session_file: Path, port: int) -> list[str]:
    """The --set lines that make the game graph this participant's session."""
    p, e, n = participant.self_report
    # Quoted: the values are read as YAML, and an id like 007 must stay a string.
    sets = [f"game_node.participant_id='{participant.participant_id}'", f"game_node.group='{participant.group}'",
            f"game_node.self_report=[{p!r}, {e!r}, {n!r}]", f"game_node.session_file='{session_file}'",
            f"game_node.port={port}", f"planner_node.mode={robot}"]
    if robot == "comfort":   # the paper's m_r schedule, with the player as the user
        sets.append(f"planner_node.user_track_id={humans}")
    return sets


def game_rules(raw: dict[str, Any]) -> GameConfig:
    """The game's rules as the config sets them (game_node's parameters)."""
    values = (raw.get("game_node") or {}).get(orchestrate_config.PARAMS_KEY) or {}
    known = {k: v for k, v in values.items() if k in GameConfig.__dataclass_fields__}
    try:
        rules = replace_checked(GameConfig(), known)
        rules.validate()
    except (ValueError, GameError) as err:
        raise orchestrate_config.OrchestrationError(f"game_node.{err}") from None
    return rules


def run_session(participant: Participant, *, out: Path, robot: str = "active", humans: int = 10, seed: int = 0,
                port: int = 8080, sets: Sequence[str] = (), config_path: Path = GAME_CONFIG,
                extra: dict[str, Any] | None = None, say: Any = print) -> tuple[int, Path]:
    """Run one session through the orchestrator; returns (exit code, session folder)."""
    if robot not in ROBOT_MODES:
        raise orchestrate_config.OrchestrationError(f"--robot: {robot!r} is not one of {', '.join(ROBOT_MODES)}")
    now = datetime.datetime.now(datetime.timezone.utc)
    name = f"{participant.participant_id}-{now:%Y%m%d-%H%M%S}"
    folder = out / name
    session_file = (folder / SESSION_FILE).resolve()
    base = orchestrate_config.load_config(config_path)
    raw = orchestrate_config.apply_overrides(base, {"name": name, "humans": humans, "seed": seed},
                                      [*session_sets(participant, robot, humans, session_file, port), *sets])
    rules = game_rules(raw)
    dt_s = float(((raw.get("sim_node") or {}).get(orchestrate_config.PARAMS_KEY) or {}).get(DT_KEY, 0.25))
    steps = math.ceil(rules.total_s / dt_s - 1e-9)
    raw["run"].update(steps=steps, timeout_s=max(float(raw["run"].get("timeout_s", 0)), 3.0 * rules.total_s + 120.0))
    config = orchestrate_config.parse_config(raw)
    info = {"config_file": str(config_path), "config": raw, "git_commit": provenance.git_commit(config_path.parent),
            "command": list(sys.argv)}
    code = orchestrate.run(config, out, info, say=say)
    if (folder / SESSION_FILE).exists():
        data = read_session(folder)
        data.update(robot=robot, seed=seed, humans=humans, exit_code=code, **(extra or {}))
        write_session(folder / SESSION_FILE, data)
    return code, folder


def summary_lines(folder: Path) -> list[str]:
    """The session's phases and counters, from its session file."""
    data = read_session(folder)
    lines = [f"session {folder}: participant {data['participant_id']} (group {data['group'] or '-'}), "
             f"player track {data['player_track_id']}, finished: {data.get('finished')}"]
    for phase in data["phases"]:
        lines.append(f"  {phase['name']:<6} {phase['start_s']:6.1f}-{phase['end_s']:6.1f} s  targets {phase['targets']}  "
                     f"collisions {phase['collisions']}  score {phase['score']}")
    return lines


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="game", description=__doc__.split("\n\n")[0])
    parser.add_argument("--port", type=int, default=8080, help="port of the pages on 127.0.0.1 (default 8080)")
    parser.add_argument("--robot", choices=ROBOT_MODES, default="active",
                        help="the robot's planner: active, or comfort with the player as the user")
    parser.add_argument("--out", type=Path, default=Path("sessions"), help="folder of the sessions (default sessions/)")
    parser.add_argument("--participant", help="skip the start page: the participant's id")
    parser.add_argument("--group", default="", help="with --participant: the group label")
    parser.add_argument("--pen", type=float, nargs=3, metavar=("P", "E", "N"),
                        help="with --participant: the self-reported P, E, N")
    parser.add_argument("--humans", type=int, default=10, help="crowd size (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed (default 0)")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="any node parameter, e.g. game_node.trial_s=30 (repeatable)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.participant is not None:
            if args.pen is None:
                raise SessionError("--participant needs --pen P E N (the self-report)")
            p, e, n = args.pen
            participant = parse_participant({"participant_id": args.participant, "group": args.group,
                                             "p": p, "e": e, "n": n})
        else:
            participant = wait_for_participant(args.port)
        code, folder = run_session(participant, out=args.out, robot=args.robot, humans=args.humans, seed=args.seed,
                                   port=args.port, sets=args.sets)
        if (folder / SESSION_FILE).exists():
            print("\n".join(summary_lines(folder)))
        return code
    except (SessionError, orchestrate_config.OrchestrationError, yaml.YAMLError) as err:
        print(f"game: {err}", file=sys.stderr)
        return orchestrate.EXIT_CONFIG
    except OSError as err:   # the port is taken, or the output folder cannot be written
        print(f"game: {err}", file=sys.stderr)
        return orchestrate.EXIT_CONFIG
    except KeyboardInterrupt:
        return orchestrate.EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
