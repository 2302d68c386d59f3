"""Screenshot of the game for the README: a bot plays part I while a headless Chromium watches.

    source tools/env.sh && python tools/game_screenshot.py docs/game.png [--at-s 20]

Starts `crowd_study.play` with a bot (lock-step, as `crowd_study.bots` runs them), opens the
player's page once the game is `--at-s` simulated seconds in, saves the screenshot, then stops
the session (SIGINT: the orchestrator stops its nodes).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from crowd_study.bots import LOCKSTEP
from crowd_study.browser import headless_chromium, wait_for_state


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="the PNG to write")
    parser.add_argument("--at-s", type=float, default=20.0, help="simulated time of the screenshot (s)")
    args = parser.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/"
    with tempfile.TemporaryDirectory(prefix="game-screenshot-") as tmp:
        sets = [s for s in LOCKSTEP if not s.startswith("game_node.port")] + [
            "game_node.bot_pen=[0.6, 0.5, -0.4]", "game_node.trial_s=0", f"game_node.part1_s={args.at_s + 30}",
            "game_node.part2_s=0"]
        game = subprocess.Popen([sys.executable, "-m", "crowd_study.play", "--participant", "demo", "--pen", "0.6", "0.5",
                                 "-0.4", "--port", str(port), "--out", tmp, *(a for s in sets for a in ("--set", s))],
                                stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, env=dict(os.environ))
        driver = headless_chromium()
        try:
            wait_for_state(url, lambda s: s.get("time_s", 0) >= args.at_s, 300)
            driver.get(url)
            time.sleep(1.0)   # a few polls of /state, so the page has drawn
            args.out.parent.mkdir(parents=True, exist_ok=True)
            driver.save_screenshot(str(args.out))
        finally:
            driver.quit()
            game.send_signal(signal.SIGINT)
            game.wait(timeout=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
