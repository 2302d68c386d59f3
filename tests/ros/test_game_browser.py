"""The game in a real browser: `game` serves the start page, a headless Chromium enters a
participant and holds arrow keys and W, and the session's bag shows the player's agent moving
the way the keys said, and the estimator holding a belief about it."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from crowd_bags import bag
from crowd_study.browser import browser_paths, game_state, headless_chromium, wait_for_state

pytestmark = [pytest.mark.ros, pytest.mark.slow,
              pytest.mark.skipif(browser_paths() is None, reason="chromium and chromium-driver are not installed "
                                 "(make test installs them when run as root): browser test skipped")]

SPEED = 2.2      # the game's default key speed (m/s)
DT_S = 0.25
PART1_S = 15.0
HUMANS = 4


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _hold(driver, key: str, seconds: float) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).key_down(key).perform()
    time.sleep(seconds)   # a person holding a key: wall time is what the real-time game runs on
    ActionChains(driver).key_up(key).perform()


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    out = tmp_path_factory.mktemp("sessions")
    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    game = subprocess.Popen(
        [sys.executable, "-m", "crowd_study.play", "--port", str(port), "--out", str(out), "--humans", str(HUMANS),
         "--set", "game_node.trial_s=0", "--set", f"game_node.part1_s={PART1_S}", "--set", "game_node.part2_s=0"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    driver = headless_chromium()
    try:
        wait_for_state(url, lambda s: s.get("phase") == "lobby", 60)
        driver.get(url)
        for field, value in (("participant_id", "tester01"), ("group", "A"), ("p", "0.3"), ("e", "0.2"), ("n", "-0.1")):
            box = driver.find_element(By.ID, field)
            box.clear()
            box.send_keys(value)
        driver.find_element(By.ID, "begin").click()
        # The graph starts, then the game's own server answers on the same port; wait for steps.
        wait_for_state(url, lambda s: s.get("phase") == "part1" and s.get("time_s", 0) > 0.5, 180)
        driver.find_element(By.ID, "world").click()
        _hold(driver, Keys.ARROW_RIGHT, 3.0)
        _hold(driver, "w", 2.0)
        driver.save_screenshot(str(out / "screenshot.png"))
        output, _ = game.communicate(timeout=240)
    finally:
        driver.quit()
        if game.poll() is None:
            game.kill()
    assert game.returncode == 0, output
    folders = [p.parent for p in out.rglob("session.yaml")]
    assert len(folders) == 1, output
    assert game_state(url) is None   # the session is over: nothing serves the port any more
    return folders[0], out


def test_the_session_file_holds_what_the_start_page_took(session: tuple[Path, Path]) -> None:
    folder, _ = session
    data = yaml.safe_load((folder / "session.yaml").read_text())
    assert data["participant_id"] == "tester01" and data["group"] == "A"
    assert data["self_report"] == {"p": 0.3, "e": 0.2, "n": -0.1}
    assert data["player_track_id"] == HUMANS and data["player"] == "keys" and data["finished"] is True
    assert [(p["name"], p["start_s"], p["end_s"]) for p in data["phases"]] == [("part1", 0.0, PART1_S)]
    assert (session[1] / "screenshot.png").stat().st_size > 0


def test_the_player_moved_the_way_the_keys_said(session: tuple[Path, Path]) -> None:
    folder, _ = session
    positions = np.array([[m.pose.pose.position.x, m.pose.pose.position.y]
                          for _, _, m in bag.read_messages(folder / "bag", ["player/odom"])])
    assert len(positions) == PART1_S / DT_S + 1
    steps = np.diff(positions, axis=0) / DT_S
    right = np.all(np.abs(steps - [SPEED, 0.0]) < 1e-6, axis=1)
    up = np.all(np.abs(steps - [0.0, SPEED]) < 1e-6, axis=1)
    still = np.all(np.abs(steps) < 1e-9, axis=1)
    # Held 3 s and 2 s: about 12 and 8 steps (the real-time clock and the page's latency blur the edges).
    assert 8 <= right.sum() <= 16 and 5 <= up.sum() <= 11
    # Nothing else: standing before, between and after; right keys come before the W key.
    assert np.all(right | up | still), steps[~(right | up | still)]
    assert np.flatnonzero(right).max() < np.flatnonzero(up).min()
    commands = [(m.twist.linear.x, m.twist.linear.y) for _, _, m in bag.read_messages(folder / "bag", ["player/cmd_vel"])]
    assert (SPEED, 0.0) in commands and (0.0, SPEED) in commands


def test_the_estimator_holds_a_belief_about_the_player(session: tuple[Path, Path]) -> None:
    folder, _ = session
    updates = [b.num_updates for _, _, m in bag.read_messages(folder / "bag", ["personality/beliefs"])
               for b in m.beliefs if b.track_id == HUMANS]
    assert updates and max(updates) > 10
    tracked = {a.track_id for _, _, m in bag.read_messages(folder / "bag", ["tracked_agents"]) for a in m.agents}
    assert HUMANS in tracked   # the player is one more tracked person
