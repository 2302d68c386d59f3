"""A headless Chromium driven by selenium: for the game's browser test and its screenshot.

Uses Debian's ``chromium`` and ``chromium-driver`` (``tools/browser.sh`` installs them);
selenium downloads nothing when both paths are given.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import urllib.error
import urllib.request
from typing import Any

CHROMIUM = "chromium"
CHROMEDRIVER = "chromedriver"
WINDOW = "900,1000"


def browser_paths() -> tuple[str, str] | None:
    """(chromium, chromedriver) when both are installed, else None."""
    chromium, driver = shutil.which(CHROMIUM), shutil.which(CHROMEDRIVER)
    return (chromium, driver) if chromium and driver else None


def headless_chromium() -> Any:
    """A selenium WebDriver on a headless Chromium (no sandbox when root: Chromium refuses one then)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    paths = browser_paths()
    if paths is None:
        raise RuntimeError(f"{CHROMIUM} and {CHROMEDRIVER} are not installed (tools/browser.sh installs them as root)")
    options = webdriver.ChromeOptions()
    options.binary_location = paths[0]
    for flag in ("--headless=new", "--disable-gpu", "--disable-dev-shm-usage", f"--window-size={WINDOW}"):
        options.add_argument(flag)
    if os.geteuid() == 0:
        options.add_argument("--no-sandbox")
    return webdriver.Chrome(service=Service(paths[1]), options=options)


def game_state(url: str, timeout_s: float = 2.0) -> dict[str, Any] | None:
    """The game's /state, or None while no server answers."""
    try:
        with urllib.request.urlopen(url.rstrip("/") + "/state", timeout=timeout_s) as reply:
            state: dict[str, Any] = json.loads(reply.read())
            return state
    except (urllib.error.URLError, ConnectionError, TimeoutError, json.JSONDecodeError):
        return None


def wait_for_state(url: str, ready: Any, timeout_s: float, poll_s: float = 0.2) -> dict[str, Any]:
    """Poll /state until `ready(state)`; raises TimeoutError naming the last state."""
    deadline = time.monotonic() + timeout_s
    state = None
    while time.monotonic() < deadline:
        state = game_state(url)
        if state is not None and ready(state):
            return state
        time.sleep(poll_s)
    raise TimeoutError(f"the game at {url} did not get ready within {timeout_s:.0f} s; last state: {state}")
