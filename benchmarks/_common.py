"""Shared benchmark helpers: import path, result JSON (with date, machine, commit), tables.

Importing this module puts the pure packages under src/ on sys.path, as pytest.ini does,
so a benchmark runs as `python benchmarks/bench_x.py` without a built workspace.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO_ROOT / "benchmarks" / "results"

for _package in ("crowd_wiring", "crowd_bags", "personality_estimator", "crowd_sim_node", "active_planner", "crowd_tools"):
    _path = str(REPO_ROOT / "src" / _package)
    if _path not in sys.path:
        sys.path.insert(0, _path)


def git_commit() -> str:
    """Short commit hash of the checkout, or "uncommitted" when there is none."""
    try:
        result = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=REPO_ROOT, capture_output=True, text=True, check=True, timeout=10,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "uncommitted"
    return result.stdout.strip() or "uncommitted"


def git_dirty() -> bool | None:
    """Whether the checkout has uncommitted changes to tracked files (None when git cannot say)."""
    try:
        result = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                                capture_output=True, text=True, check=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(result.stdout.strip())


def cpu_model() -> str:
    """The CPU's model name (hosts of one machine kind differ by several times)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict[str, Any]:
    return {
        "node": platform.node(),
        "cpu_model": cpu_model(),
        "processor": platform.processor() or platform.machine(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        # The machine may be shared: a high load inflates the timings.
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }


def write_result(name: str, rows: list[dict[str, Any]], meta: dict[str, Any] | None = None) -> Path:
    """Write benchmarks/results/<name>.json with the rows plus date (UTC), machine and commit."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    record = {
        "name": name,
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": machine_info(),
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
        "meta": meta or {},
        "rows": rows,
    }
    path.write_text(json.dumps(record, indent=2) + "\n")
    return path


def _cell(value: Any) -> str:
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def print_table(rows: list[dict[str, Any]]) -> None:
    """Print rows (dicts with the same keys) as an aligned text table."""
    if not rows:
        print("(no rows)")
        return
    keys = list(rows[0])
    cells = [[_cell(row.get(key, "")) for key in keys] for row in rows]
    widths = [max(len(key), *(len(line[k]) for line in cells)) for k, key in enumerate(keys)]
    print("  ".join(key.rjust(width) for key, width in zip(keys, widths, strict=True)))
    for line in cells:
        print("  ".join(cell.rjust(width) for cell, width in zip(line, widths, strict=True)))
