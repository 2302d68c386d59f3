"""The package graph stays what the README says: each package imports only the workspace
packages its package.xml depends on, the README's package table lists exactly those
dependencies, and the run launcher starts without the plotting and statistics libraries."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = sorted(p.parent.name for p in REPO.glob("src/*/setup.py"))
WORKSPACE = set(PYTHON_PACKAGES) | {"crowd_msgs"}


def declared_dependencies(package: str) -> set[str]:
    """Workspace packages named by `package`'s package.xml (exec_depend or depend)."""
    root = ET.parse(REPO / "src" / package / "package.xml").getroot()
    return {e.text for e in root if e.tag in ("exec_depend", "depend") and e.text in WORKSPACE}


def imported_packages(package: str, started: bool = False) -> dict[str, set[str]]:
    """Workspace package -> the modules of `package` that import it (lazy imports included);
    `started` counts a node module named in a string too (`'active_planner.planner_node'`:
    the orchestrator starts it in its own process)."""
    found: dict[str, set[str]] = {}
    for path in sorted((REPO / "src" / package / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else
                     [node.value] if started and isinstance(node, ast.Constant) and isinstance(node.value, str)
                     and re.fullmatch(r"\w+\.\w+_node", node.value) else [])
            for name in names:
                top = name.split(".")[0]
                if top in WORKSPACE and top != package:
                    found.setdefault(top, set()).add(path.name)
    return found


def readme_table() -> dict[str, set[str]]:
    """Package -> dependencies, from the package table (`| `pkg` | job | deps |`) of the
    README's layout section."""
    layout = (REPO / "README.md").read_text().split("## Layout and design", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `(\w+)` \| [^|]+ \| ([^|]*) \|$", layout, flags=re.MULTILINE)
    return {name: set(re.findall(r"`(\w+)`", deps)) for name, deps in rows}


def test_every_import_is_a_declared_dependency():
    undeclared = {package: {dep: sorted(users) for dep, users in imported_packages(package).items()
                            if dep not in declared_dependencies(package)}
                  for package in PYTHON_PACKAGES}
    assert not {p: d for p, d in undeclared.items() if d}, f"imports without a package.xml dependency: {undeclared}"


def test_every_declared_dependency_is_imported():
    # A dependency nothing imports or starts is a stale edge of the graph. crowd_msgs is exempt:
    # the bag library reads its .msg files and the recorder imports message classes by name.
    unused = {package: sorted(declared_dependencies(package) - {"crowd_msgs"}
                              - set(imported_packages(package, started=True)))
              for package in PYTHON_PACKAGES}
    assert not {p: d for p, d in unused.items() if d}, f"package.xml dependencies never imported: {unused}"


def test_the_readme_package_table_is_the_package_graph():
    table = readme_table()
    assert set(table) == WORKSPACE, f"README package table lists {sorted(table)}, the workspace has {sorted(WORKSPACE)}"
    graph = {package: declared_dependencies(package) for package in PYTHON_PACKAGES} | {"crowd_msgs": set()}
    assert table == graph


def test_the_launcher_starts_without_plotting_or_statistics():
    # The orchestrator is started once per run: matplotlib and scipy would add a second to each.
    code = ("import sys, crowd_tools.orchestrate, crowd_tools.main_job; "
            "print(sorted(m for m in ('matplotlib', 'scipy', 'torch') if m in sys.modules))")
    paths = [str(REPO / "src" / package) for package in PYTHON_PACKAGES]
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                            env={"PYTHONPATH": ":".join(paths + sys.path), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "[]"


def test_every_package_lists_its_modules_in_all():
    stale = {}
    for package in PYTHON_PACKAGES:
        init = REPO / "src" / package / package / "__init__.py"
        assignments = [node.value for node in ast.parse(init.read_text()).body
                       if isinstance(node, ast.Assign) and [t.id for t in node.targets if isinstance(t, ast.Name)] == ["__all__"]]
        listed = ast.literal_eval(assignments[0]) if assignments else None
        modules = sorted(p.stem for p in init.parent.glob("*.py") if p.stem != "__init__")
        if listed != modules:
            stale[package] = (listed, modules)
    assert not stale, f"__all__ (listed, modules) differ: {stale}"
