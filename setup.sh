# Source me: `source setup.sh` gives a shell with the casescan venv, ROS 2 Jazzy and the
# workspace overlay (ros2_ws/install) active. Run `make build` first.
if [ -n "${BASH_SOURCE[0]:-}" ]; then _cs_top="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
else _cs_top="$(cd "$(dirname "${(%):-%x}")" && pwd)"; fi
. "$_cs_top/tools/env.sh"
if [ -f "$_cs_top/ros2_ws/install/local_setup.sh" ]; then
  COLCON_CURRENT_PREFIX="$_cs_top/ros2_ws/install" . "$_cs_top/ros2_ws/install/local_setup.sh"
else
  echo "casescan: workspace not built yet; run 'make build'" >&2
fi
case ":$PATH:" in *":$_cs_top/bin:"*) ;; *) PATH="$_cs_top/bin:$PATH"; export PATH ;; esac
unset _cs_top
