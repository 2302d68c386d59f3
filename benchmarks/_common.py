"""Shared benchmark helpers: import path, result JSON (with its provenance), tables.

Importing this module puts the pure packages under src/ on sys.path, as pytest.ini does,
so a benchmark runs as `python benchmarks/bench_x.py` without a built workspace.

Every result file, and every section of a benchmark that runs in sections, records its own
provenance (`provenance()`): date, commit, dirty flag, machine with the CPU model, library
versions. A rerun of some sections keeps the file's other sections only when they come from
the same clean commit on the same CPU (`write_sections`), so one file never mixes code.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO_ROOT / "benchmarks" / "results"

for _package in ("crowd_wiring", "crowd_bags", "personality_estimator", "crowd_sim_node", "active_planner", "crowd_tools"):
    _path = str(REPO_ROOT / "src" / _package)
    if _path not in sys.path:
        sys.path.insert(0, _path)

from crowd_tools import provenance as code_provenance  # noqa: E402  (found through the paths above when run from a checkout)


def git_commit() -> str:
    """Short commit hash of the checkout, or "uncommitted" when there is none."""
    return code_provenance.head(REPO_ROOT, short=True) or "uncommitted"


def git_dirty() -> bool | None:
    """Whether the checkout has uncommitted changes to tracked files other than the benchmarks' own results
    (a run that follows another in one checkout measures the same code), None when git cannot say."""
    return code_provenance.tree_changed(REPO_ROOT, excluded=(RESULTS_DIR.relative_to(REPO_ROOT).as_posix(),))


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


# The libraries the timings and figures depend on (a numba or torch upgrade moves them).
LIBRARIES = ("numpy", "numba", "torch", "scipy", "rosbags")


def library_versions() -> dict[str, str]:
    """Installed version of each of LIBRARIES ("not installed" when absent)."""
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def provenance() -> dict[str, Any]:
    """What a measurement depends on besides its inputs: date (UTC), code, machine, libraries."""
    return {
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
        "machine": machine_info(),
        "libraries": library_versions(),
    }


def write_result(name: str, rows: list[dict[str, Any]], meta: dict[str, Any] | None = None,
                 results_dir: Path = RESULTS_DIR) -> Path:
    """Write <results_dir>/<name>.json: the rows, their provenance and `meta`."""
    results_dir.mkdir(parents=True, exist_ok=True)
    path = results_dir / f"{name}.json"
    record = {"name": name, **provenance(), "meta": meta or {}, "rows": rows}
    path.write_text(json.dumps(record, indent=2) + "\n")
    return path


def same_code(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two provenances measured the same clean commit on the same CPU with the same libraries."""
    return (a.get("git_commit") == b.get("git_commit") and a.get("git_dirty") is False and b.get("git_dirty") is False
            and a.get("machine", {}).get("cpu_model") == b.get("machine", {}).get("cpu_model")
            and a.get("libraries") == b.get("libraries"))


def write_sections(name: str, sections: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]],
                   meta: dict[str, Any] | None = None, results_dir: Path = RESULTS_DIR) -> Path:
    """Write <results_dir>/<name>.json from the sections just run (name -> (rows, section meta)).

    Each section records its own provenance in meta["sections"][name], and each row names its
    section. The previous file's other sections are kept when they were measured on this same
    clean commit, CPU and libraries; otherwise they are dropped, and the dropped ones printed.
    """
    here = provenance()
    section_meta = {section: {**here, **extra} for section, (_, extra) in sections.items()}
    rows = [{"section": section, **row} for section, (section_rows, _) in sections.items() for row in section_rows]
    previous = results_dir / f"{name}.json"
    if previous.is_file():
        old = json.loads(previous.read_text())
        for section, old_meta in old.get("meta", {}).get("sections", {}).items():
            if section in sections:
                continue
            if same_code(old_meta, here):
                section_meta[section] = old_meta
                rows += [row for row in old.get("rows", []) if row.get("section") == section]
            else:
                print(f"{name}: dropped section {section!r} of commit {old_meta.get('git_commit')}"
                      f"{' (dirty)' if old_meta.get('git_dirty') is not False else ''}: not this clean commit; rerun it")
    return write_result(name, rows, {**(meta or {}), "sections": section_meta}, results_dir)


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
