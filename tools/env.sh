# Source me: venv + the colcon install/ overlay (piezo_msgs typesupport, piezo_ros executables).
_piezo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$_piezo_root/tools/venv_env.sh"
# colcon's setup scripts read unset variables; keep `set -u` callers safe.
set +u
source "$_piezo_root/install/setup.bash"
unset _piezo_root
