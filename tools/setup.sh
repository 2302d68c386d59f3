#!/usr/bin/env bash
# Bring the workspace to a runnable state: .venv with the pinned Jazzy wheels, the rosidl CMake
# fix-up, and a colcon build of src/. Each phase keeps a hash stamp and is skipped when nothing
# it depends on changed, so a run on a set-up tree takes well under a second.
set -eo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"

VENV=$ROOT/.venv
DEPS_STAMP=$VENV/.crowd-deps.sha256
BUILD_STAMP=$ROOT/install/.crowd-build.sha256
COLCON_LOG=$ROOT/log/crowd-colcon-build.txt

say() { printf '[setup] %-7s %s\n' "$1" "$2"; }
die() { printf '[setup] error: %s\n' "$1" >&2; exit 1; }
elapsed() { printf '%ds' $((SECONDS - $1)); }
# This machine's pip config lists local index folders that hold only some projects; pip warns
# once for every project missing there. Drop that noise, keep every other message.
pip_install() {
    "$VENV/bin/python" -m pip install --quiet --progress-bar off "$@" \
        2> >(grep -v 'is ignored: it is neither a file nor a directory' >&2)
}

# Two make targets started together must not install or build over each other.
exec 9>"$ROOT/.setup.lock"
flock 9

# --- venv -------------------------------------------------------------------------------------
# The torch file on this machine's disk and the ros-* wheels are built for CPython 3.11.
if [ ! -x "$VENV/bin/python" ]; then
    python=${PYTHON:-$(command -v python3.11 || command -v python3 || true)}
    [ -n "$python" ] || die "no python3.11 on PATH (set PYTHON=/path/to/python3.11)"
    version=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
    [ "$version" = 3.11 ] || die "PYTHON=$python is Python $version; the pinned wheels need 3.11"
    t0=$SECONDS
    "$python" -m venv "$VENV"
    say venv "created with $("$VENV/bin/python" -V 2>&1) ($(elapsed "$t0"))"
else
    say venv "present"
fi

# --- deps -------------------------------------------------------------------------------------
# A known pip first: the one venv brings (23.2) took 77 s here against 58 s, and prints more
# index warnings. -c on the command line adds to the machine's own pip constraints;
# PIP_CONSTRAINT would replace them.
PIP_VERSION=26.3
deps_hash=$( { echo "pip==$PIP_VERSION"; cat requirements.txt constraints/jazzy.txt; } \
    | sha256sum | cut -d' ' -f1)
if [ "$(cat "$DEPS_STAMP" 2>/dev/null)" != "$deps_hash" ]; then
    t0=$SECONDS
    pip_install "pip==$PIP_VERSION"
    pip_install -r requirements.txt -c constraints/jazzy.txt
    echo "$deps_hash" > "$DEPS_STAMP"
    say deps "installed requirements.txt ($(elapsed "$t0"))"
else
    say deps "up to date"
fi

# --- fixup ------------------------------------------------------------------------------------
# The message wheels' rosidl_generator_py CMake exports name the wheel builder's Python
# (/opt/python/cp311-cp311); point them at this interpreter's headers and numpy. Checked on
# every run (about 0.1 s) so that a later manual `pip install ros-...` is mended too.
"$VENV/bin/python" - "$VENV" <<'PY'
import glob
import sys
import sysconfig

import numpy

venv = sys.argv[1]
builder_numpy = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
builder_include = "/opt/python/cp311-cp311/include/python3.11"
fixed = 0
for path in glob.glob(f"{venv}/share/*/cmake/*rosidl_generator_pyExport.cmake"):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    if "/opt/python/" not in text:
        continue
    text = text.replace(builder_numpy, numpy.get_include())
    text = text.replace(builder_include, sysconfig.get_paths()["include"])
    if "/opt/python/" in text:
        sys.exit(f"[setup] error: unexpected /opt/python path left in {path}")
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    fixed += 1
if fixed:
    print(f"[setup] fixup   rewrote {fixed} rosidl_generator_py CMake exports")
else:
    print("[setup] fixup   rosidl CMake exports already local")
PY

# --- build ------------------------------------------------------------------------------------
# Rebuild when what colcon reads changes: package manifests, build scripts, interface files,
# colcon.meta, the set of data files (symlink install links each one), the installed deps and
# the tree's location (install/ holds absolute paths). Python module edits need no rebuild:
# --symlink-install links src/ into install/.
build_hash=$(
    {
        echo "$ROOT"
        echo "$deps_hash"
        sha256sum colcon.meta
        find src \( -name build -o -name __pycache__ -o -name '.*' \) -prune -o -type f \
            \( -name package.xml -o -name CMakeLists.txt -o -name setup.py -o -name setup.cfg \
               -o -name '*.msg' -o -name '*.srv' -o -name '*.action' \) -print0 \
            | sort -z | xargs -0 -r sha256sum
        find src -type f \( -path '*/config/*' -o -path '*/launch/*' -o -path '*/resource/*' \) \
            | sort
    } | sha256sum | cut -d' ' -f1
)
if [ -f install/setup.bash ] && [ "$(cat "$BUILD_STAMP" 2>/dev/null)" = "$build_hash" ]; then
    say build "up to date"
else
    t0=$SECONDS
    mkdir -p log
    # A clean environment for colcon: the venv as the only underlay, not a previous install/.
    # shellcheck source=tools/env.sh
    source tools/env.sh --no-workspace
    # colcon builds a package whose package.xml does not parse as a plain Python package,
    # without a word; parse each one first so that the error names the file and the fault.
    mapfile -d '' manifests < <(find src -name package.xml -not -path '*/build/*' -print0)
    python - "${manifests[@]}" <<'PY'
import sys

from catkin_pkg.package import InvalidPackage, parse_package

for path in sys.argv[1:]:
    try:
        parse_package(path)
    except InvalidPackage as err:
        sys.exit("[setup] error: " + " ".join(str(err).split()))
PY
    rm -f "$BUILD_STAMP"  # a build that fails part-way must not leave the old stamp valid
    if ! colcon build --symlink-install --base-paths src --metas colcon.meta \
            > "$COLCON_LOG" 2>&1; then
        tail -n 40 "$COLCON_LOG" >&2
        die "colcon build failed (full output: ${COLCON_LOG#"$ROOT"/})"
    fi
    echo "$build_hash" > "$BUILD_STAMP"
    say build "colcon build --symlink-install ($(elapsed "$t0"))"
fi
