"""`pytest -m "not ros"` collects from a checkout whose workspace is not built or sourced: the
pure tests need only the venv, and the ROS tests under tests/ros/ skip instead of failing."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def test_pure_tests_collect_without_the_workspace():
    # A fresh shell that enters only the venv (tools/env.sh --no-workspace): no install/ anywhere.
    env = {"HOME": os.environ.get("HOME", "/tmp"), "PATH": os.defpath, "LANG": "C.UTF-8",
           "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "0")}
    command = 'source tools/env.sh --no-workspace && python -m pytest --collect-only -q -m "not ros" -p no:cacheprovider'
    result = subprocess.run(["bash", "-c", command], cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "error" not in result.stdout.lower().split("short test summary info")[-1], result.stdout[-3000:]
    collected = [line for line in result.stdout.splitlines() if "::" in line]
    assert not [line for line in collected if line.startswith("tests/ros/")], "a tests/ros/ test is not marked ros"
    assert any(line.startswith("tests/test_packages.py::") for line in collected)
