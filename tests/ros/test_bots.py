"""Twelve synthetic participants of known PEN play a short part I through the real game graph
(lock-step), then `study` prints and saves the study's tables from their sessions."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from crowd_bags import bag
from crowd_study.bot import bot_pens

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(1800)]   # 12 graphs start and stop

COUNT = 12
PART1_S = 10.0
HUMANS = 4
SPEED = 2.2


@pytest.fixture(scope="module")
def bots(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("bots")
    done = subprocess.run(
        [sys.executable, "-m", "crowd_study.bots", "--count", str(COUNT), "--part1-s", str(PART1_S),
         "--humans", str(HUMANS), "--jobs", "2", "--out", str(out)],
        capture_output=True, text=True, timeout=1700, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert done.returncode == 0, done.stdout + done.stderr
    return out, done.stdout


def test_every_bot_played_part_one_with_its_own_personality(bots: tuple[Path, str]) -> None:
    out, _ = bots
    folders = sorted(p.parent for p in out.rglob("session.yaml"))
    assert len(folders) == COUNT
    pens = bot_pens(COUNT, 0)
    for i, folder in enumerate(folders):
        data = yaml.safe_load((folder / "session.yaml").read_text())
        assert data["participant_id"] == f"bot{i + 1:02d}" and data["player"] == "bot" and data["finished"]
        assert data["bot_pen"] == pytest.approx(list(pens[i])) and data["self_report"] == pytest.approx(
            dict(zip("pen", pens[i])))
        assert [p["name"] for p in data["phases"]] == ["part1"]
        # A bot plays through the keys: every command is one of the key velocities, and it walked.
        speeds = [np.hypot(m.twist.linear.x, m.twist.linear.y)
                  for _, _, m in bag.read_messages(folder / "bag", ["player/cmd_vel"])]
        assert len(speeds) >= PART1_S / 0.25 and np.allclose(np.minimum(np.abs(np.array(speeds) - SPEED), speeds), 0)
        assert max(speeds) == pytest.approx(SPEED)


def test_study_prints_and_saves_the_tables(bots: tuple[Path, str]) -> None:
    out, printed = bots
    assert "| factor | Spearman rho | p (one-sided, rho > 0) | n |" in printed and "weighted F1" in printed
    report = json.loads((out / "study" / "study.json").read_text())
    assert report["sessions"] == COUNT and report["scored"] == COUNT   # the game's robot sees the whole room
    assert report["spearman"]["overall"]["n"] == 3 * COUNT
    for name in ("P", "E", "N", "overall"):
        assert -1 <= report["spearman"][name]["rho"] <= 1 and 0 <= report["spearman"][name]["p_one_sided"] <= 1
    assert np.array(report["categories"]["confusion"]).sum() == COUNT
    assert 0 <= report["categories"]["accuracy"] <= 1
    with (out / "study" / "participants.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == COUNT and all(r["est_p"] != "" for r in rows)
    groups = {r["group"] for r in rows}
    if groups == {"aggressive", "shy"}:   # the bots' groups are their PEN's two classes
        assert report["mann_whitney"]["groups"] == ["aggressive", "shy"]
    for name in ("tables.md", "entropy.csv", "correlation.png", "confusion.png", "entropy.png"):
        assert (out / "study" / name).stat().st_size > 0
