# Source this file from bash to enter the workspace environment:
#   source tools/env.sh                  venv + ROS variables + the built workspace (install/)
#   source tools/env.sh --no-workspace   venv + ROS variables only (what colcon builds in)
# Safe to source more than once and under `set -eo pipefail`; `set -u` is lifted while
# colcon's setup.bash runs, because that script reads unset variables.

_crowd_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

if [ ! -f "$_crowd_root/.venv/bin/activate" ]; then
    echo "tools/env.sh: no .venv in $_crowd_root; run 'make setup' first" >&2
    unset _crowd_root
    return 1
fi

_crowd_nounset=0
case $- in *u*) _crowd_nounset=1; set +u ;; esac

# shellcheck disable=SC1091
source "$_crowd_root/.venv/bin/activate"

# The ros-* wheels live in the venv prefix: the ament index and CMake find them only through
# these two variables. Reset rather than appended so that sourcing twice changes nothing.
export AMENT_PREFIX_PATH="$VIRTUAL_ENV"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV"
unset COLCON_PREFIX_PATH
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

if [ "${1:-}" != "--no-workspace" ]; then
    if [ -f "$_crowd_root/install/setup.bash" ]; then
        # shellcheck disable=SC1091
        source "$_crowd_root/install/setup.bash"
    else
        echo "tools/env.sh: no install/setup.bash; run 'make setup' to build the workspace" >&2
    fi
fi

[ "$_crowd_nounset" = 1 ] && set -u
unset _crowd_root _crowd_nounset
true
