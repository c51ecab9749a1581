# Source me: venv + the colcon install/ overlay (piezo_msgs typesupport, piezo_ros executables).
_piezo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$_piezo_root/tools/venv_env.sh"
# colcon's setup scripts read unset variables; keep `set -u` callers safe.
set +u
source "$_piezo_root/install/setup.bash"
# pip-only users have no `ros2`: put the package's executables (piezo-ros, piezo-bag, ...) on PATH.
export PATH="$_piezo_root/install/piezo_ros/lib/piezo_ros:$PATH"
unset _piezo_root
