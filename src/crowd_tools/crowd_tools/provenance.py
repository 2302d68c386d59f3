"""Which code produced a result: the git commit of a checkout and whether it had changes (ROS-free).

Experiments and benchmarks both stamp their outputs with it; each excludes its own outputs, so a
run that follows another in one checkout, rewriting tracked result files, still measures clean code.
"""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from pathlib import Path

# The experiments' own outputs, relative to the checkout's top: a sweep rewriting its tracked records
# and report changes no code.
EXPERIMENT_OUTPUTS = ("results", "RESULTS.md")


def _git(where: Path, *args: str) -> str | None:
    """git's output in ``where``, or None when git fails or is missing."""
    try:
        done = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True, check=False,
                              timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def tree_changed(where: Path, excluded: Sequence[str] = ()) -> bool | None:
    """Whether the checkout holding ``where`` has uncommitted changes to tracked files outside ``excluded``
    (paths relative to the checkout's top), or None when git cannot say."""
    top = _git(where, "rev-parse", "--show-toplevel")
    if not top:
        return None
    status = _git(Path(top), "status", "--porcelain", "--untracked-files=no", "--", ".",
                  *(f":(exclude){path}" for path in excluded))
    return None if status is None else bool(status)


def head(where: Path, short: bool = False) -> str | None:
    """The commit checked out where ``where`` lies (abbreviated with ``short``), or None."""
    return _git(where, "rev-parse", *(["--short"] if short else []), "HEAD") or None


def git_commit(where: Path, excluded: Sequence[str] = EXPERIMENT_OUTPUTS) -> str:
    """The commit of the checkout holding ``where``, '+dirty' when ``tree_changed``, or 'unknown'."""
    commit = head(where)
    if not commit:
        return "unknown"
    return commit + ("+dirty" if tree_changed(where, excluded) else "")


def code_commit() -> str:
    """`git_commit` of the checkout this package runs from: the code that ran a run, wherever its
    config and outputs lie (a run written outside the checkout once recorded 'unknown')."""
    return git_commit(Path(__file__).resolve().parent)
