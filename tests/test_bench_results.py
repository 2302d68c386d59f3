"""Benchmark results stay tied to their code: every section records its own provenance, and
a rerun keeps another section only when it was measured on the same clean commit and CPU."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import _common  # noqa: E402


@pytest.fixture()
def at_commit(monkeypatch):
    """Pretend the checkout is at `commit` (clean unless `dirty`)."""
    def set_commit(commit: str, dirty: bool = False) -> None:
        monkeypatch.setattr(_common, "git_commit", lambda: commit)
        monkeypatch.setattr(_common, "git_dirty", lambda: dirty)
    return set_commit


def _read(path: Path) -> dict:
    return json.loads(path.read_text())


def test_a_result_records_commit_dirty_flag_cpu_and_libraries(tmp_path, at_commit):
    at_commit("abc1234", dirty=True)
    record = _read(_common.write_result("x", [{"a": 1}], {"k": 2}, results_dir=tmp_path))
    assert (record["git_commit"], record["git_dirty"]) == ("abc1234", True)
    assert record["machine"]["cpu_model"] and set(record["libraries"]) == set(_common.LIBRARIES)
    assert record["libraries"]["numpy"] != "not installed"
    assert record["meta"] == {"k": 2} and record["rows"] == [{"a": 1}]


def test_a_rerun_keeps_sections_of_the_same_clean_commit(tmp_path, at_commit):
    at_commit("abc1234")
    _common.write_sections("p", {"latency": ([{"ms": 19.1}], {}), "quality": ([{"q": 0.5}], {})}, results_dir=tmp_path)
    record = _read(_common.write_sections("p", {"latency": ([{"ms": 20.0}], {"quick": True})}, results_dir=tmp_path))
    assert record["rows"] == [{"section": "latency", "ms": 20.0}, {"section": "quality", "q": 0.5}]
    assert record["meta"]["sections"]["latency"]["quick"] is True
    assert {s["git_commit"] for s in record["meta"]["sections"].values()} == {"abc1234"}


@pytest.mark.parametrize("commit,dirty", [("def5678", False), ("abc1234", True)])
def test_a_rerun_drops_sections_of_another_commit_or_a_dirty_tree(tmp_path, at_commit, capsys, commit, dirty):
    at_commit("abc1234")
    _common.write_sections("p", {"latency": ([{"ms": 19.1}], {}), "quality": ([{"q": 0.5}], {})}, results_dir=tmp_path)
    at_commit(commit, dirty)
    record = _read(_common.write_sections("p", {"latency": ([{"ms": 31.2}], {})}, results_dir=tmp_path))
    assert record["rows"] == [{"section": "latency", "ms": 31.2}]
    assert list(record["meta"]["sections"]) == ["latency"]
    assert record["meta"]["sections"]["latency"]["git_commit"] == record["git_commit"] == commit
    assert "dropped section 'quality' of commit abc1234" in capsys.readouterr().out


def test_a_section_measured_on_another_cpu_is_dropped(tmp_path, at_commit, monkeypatch):
    at_commit("abc1234")
    monkeypatch.setattr(_common, "cpu_model", lambda: "CPU A")
    _common.write_sections("p", {"latency": ([{"ms": 19.1}], {}), "quality": ([{"q": 0.5}], {})}, results_dir=tmp_path)
    monkeypatch.setattr(_common, "cpu_model", lambda: "CPU B")
    record = _read(_common.write_sections("p", {"latency": ([{"ms": 9.0}], {})}, results_dir=tmp_path))
    assert list(record["meta"]["sections"]) == ["latency"]
    assert record["machine"]["cpu_model"] == "CPU B"


def test_the_dirty_flag_ignores_other_benchmarks_results_but_not_code(tmp_path, monkeypatch):
    """A benchmark run after another in one checkout measures the same code: the first one's rewritten
    result file does not make the second dirty; a changed source file does."""
    import subprocess

    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "benchmarks" / "results" / "earlier.json").write_text("{}\n")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "start")
    monkeypatch.setattr(_common, "REPO_ROOT", tmp_path)
    monkeypatch.setattr(_common, "RESULTS_DIR", tmp_path / "benchmarks" / "results")
    assert _common.git_dirty() is False
    (tmp_path / "benchmarks" / "results" / "earlier.json").write_text('{"rows": []}\n')
    assert _common.git_dirty() is False
    (tmp_path / "code.py").write_text("x = 2\n")
    assert _common.git_dirty() is True
