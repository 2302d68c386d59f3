"""Every console script of the workspace, run once as installed: the command-line tools answer
--help, and each node starts far enough to refuse a bad parameter by name (exit 2, one line)."""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
# Per node: the ROS arguments of a bad start and the word its one-line error must name.
NODE_FAULTS = {
    "patrol_node": (["-p", "scenario:=maze"], "scenario"),
    "planner_node": (["-p", "time_budget_s:=-1.0"], "time_budget_s"),
    "sim_node": (["-p", "num_humans:=-3"], "num_humans"),
    "estimator_node": (["-p", "num_personalities:=0"], "num_personalities"),
    "recorder_node": ([], "bag_path"),
    "spencer_adapter": (["-p", "input_topic:=''"], "input_topic"),
    "hunav_adapter": (["-p", "input_topic:=''"], "input_topic"),
    "leg_tracker_adapter": (["-p", "input_topic:=''"], "input_topic"),
    "people_adapter": (["-p", "input_topic:=''"], "input_topic"),
    "game_node": (["-p", "player:=robot"], "player"),
}


def console_scripts() -> list[tuple[str, str]]:
    """(package, script) for every console_scripts entry of every src/*/setup.py."""
    scripts = []
    for setup in sorted(REPO.glob("src/*/setup.py")):
        for node in ast.walk(ast.parse(setup.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and " = " in node.value \
                    and ":" in node.value:
                scripts.append((setup.parent.name, node.value.split(" = ")[0].strip()))
    return scripts


def test_every_package_has_its_scripts():
    assert {name for _, name in console_scripts()} >= {"sim_node", "estimator_node", "planner_node", "replay",
                                                        "crowd_run", "train"}


@pytest.mark.parametrize("package,script", console_scripts())
def test_console_script_runs(package: str, script: str):
    path = REPO / "install" / package / "lib" / package / script
    assert path.is_file(), f"{script} is not installed at {path} (make setup builds the workspace)"
    if script in NODE_FAULTS:
        ros_args, named = NODE_FAULTS[script]
        result = subprocess.run([str(path), "--ros-args", *ros_args], capture_output=True, text=True, timeout=120)
        assert result.returncode == 2, result.stderr[-2000:]
        last = result.stderr.strip().splitlines()[-1]
        assert named in last and "Traceback" not in result.stderr, result.stderr[-2000:]
    else:
        assert not script.endswith(("_node", "_adapter")), f"add {script} to NODE_FAULTS"
        result = subprocess.run([str(path), "--help"], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr[-2000:]
        assert "usage:" in result.stdout
