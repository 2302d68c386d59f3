"""bots: synthetic participants play the game, then `study` runs over their sessions.

    python -m crowd_study.bots [--count 12] [--out sessions/bots] [--part1-s 160] [--jobs 1]
        [--humans 10] [--seed 0] [--robot active|comfort] [--set node.param=value]...

Bot i walks with a PEN drawn from the prior (`bot.bot_pens`), which is also its "self-report";
its group is the paper's two-class split of that PEN (aggressive when mean(P, E) > N, else
shy). Each bot plays part I alone (no trial, no part II by default) in its own session,
through the same graph as a person (`config/game.yaml`) but in lock-step: the simulator waits
for the bot's keys of every step, so a session's bag does not depend on the machine's speed.
Every bot meets the same world (`--seed`), so the sessions differ only by the bot's personality.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Sequence

import numpy as np

from . import study
from .bot import bot_pens

# Lock-step with waits long enough that a busy machine waits instead of stepping without an answer.
LOCKSTEP = ["sim_node.clock_mode=lockstep", "sim_node.lockstep_wait_for_estimator=true",
            "sim_node.lockstep_wait_for_player=true", "sim_node.lockstep_timeout_s=20.0",
            "planner_node.sync=lockstep", "planner_node.beliefs_wait_s=10.0", "game_node.player=bot",
            "game_node.port=0"]


def bot_command(index: int, pen: np.ndarray, args: argparse.Namespace) -> list[str]:
    """The `game` command line of bot `index`."""
    p, e, n = (float(v) for v in pen)
    group = study.two_class(pen)[0]
    sets = [*LOCKSTEP, f"game_node.bot_pen=[{p!r}, {e!r}, {n!r}]", f"game_node.trial_s={args.trial_s}",
            f"game_node.part1_s={args.part1_s}", f"game_node.part2_s={args.part2_s}", *args.sets]
    return [sys.executable, "-m", "crowd_study.play", "--participant", f"bot{index:02d}", "--group", group,
            "--pen", repr(p), repr(e), repr(n), "--out", str(args.out), "--humans", str(args.humans),
            "--seed", str(args.seed), "--robot", args.robot, *(a for s in sets for a in ("--set", s))]


def play(command: list[str], log: Path) -> int:
    with log.open("w") as handle:
        return subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, check=False).returncode


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bots", description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=12, help="number of bots (default 12)")
    parser.add_argument("--out", type=Path, default=Path("sessions/bots"), help="folder of their sessions")
    parser.add_argument("--trial-s", type=float, default=0.0, help="trial phase (s, default 0)")
    parser.add_argument("--part1-s", type=float, default=160.0, help="part I (s, default the paper's 160)")
    parser.add_argument("--part2-s", type=float, default=0.0, help="part II (s, default 0)")
    parser.add_argument("--jobs", type=int, default=1, help="sessions run at once (default 1)")
    parser.add_argument("--humans", type=int, default=10, help="crowd size (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed, the same for every bot (default 0)")
    parser.add_argument("--pen-seed", type=int, default=0, help="seed of the bots' personalities (default 0)")
    parser.add_argument("--robot", choices=("active", "comfort"), default="active", help="the robot's planner mode")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="any node parameter (repeatable)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.count < 1 or args.jobs < 1:
        print("bots: --count and --jobs must be >= 1", file=sys.stderr)
        return study.EXIT_BAD_INPUT
    args.out.mkdir(parents=True, exist_ok=True)
    logs = args.out / "logs"
    logs.mkdir(exist_ok=True)
    pens = bot_pens(args.count, args.pen_seed)
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:   # each session is its own process graph
        codes = list(pool.map(lambda i: play(bot_command(i + 1, pens[i], args), logs / f"bot{i + 1:02d}.log"),
                              range(args.count)))
    failed = [f"bot{i + 1:02d}" for i, code in enumerate(codes) if code != 0]
    if failed:
        print(f"bots: {len(failed)} sessions failed: {', '.join(failed)} (logs in {logs})", file=sys.stderr)
        return 1
    return study.main([str(args.out)])


if __name__ == "__main__":
    sys.exit(main())
