"""`pytest -m "not ros"` collects from a checkout whose workspace is not built or sourced: the
pure tests need only the venv, and the ROS tests under tests/ros/ skip instead of failing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def test_pure_tests_collect_without_the_workspace():
    # Only what a fresh shell has: no ROS variables, no install/ on any path.
    env = {key: value for key, value in os.environ.items()
           if not key.startswith(("AMENT_", "COLCON_", "ROS_", "CMAKE_")) and key not in ("PYTHONPATH", "LD_LIBRARY_PATH")}
    result = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-m", "not ros", "-p",
                             "no:cacheprovider"], cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "error" not in result.stdout.lower().split("short test summary info")[-1], result.stdout[-3000:]
    collected = [line for line in result.stdout.splitlines() if "::" in line]
    assert not [line for line in collected if line.startswith("tests/ros/")], "a tests/ros/ test is not marked ros"
    assert any(line.startswith("tests/test_packages.py::") for line in collected)
