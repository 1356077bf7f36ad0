# Environment of the casescan venv and ROS 2 workspace (sourced by setup.sh and the bootstrap).
# Works in bash and zsh. Does not build anything.
if [ -n "${BASH_SOURCE[0]:-}" ]; then _cs_here="${BASH_SOURCE[0]}"; else _cs_here="${(%):-%x}"; fi
CASESCAN_ROOT="$(cd "$(dirname "$_cs_here")/.." && pwd)"
export CASESCAN_ROOT
_cs_venv="${CASESCAN_VENV:-$CASESCAN_ROOT/.venv}"
if [ "${CASESCAN_USE_SYSTEM_ROS:-1}" != 0 ] && [ -f /opt/ros/jazzy/setup.bash ] \
    && [ -z "${AMENT_PREFIX_PATH:-}" ]; then
  # shellcheck source=/dev/null
  . /opt/ros/jazzy/setup.bash
fi
if [ -x "$_cs_venv/bin/python" ]; then
  VIRTUAL_ENV="$_cs_venv"; export VIRTUAL_ENV
  case ":$PATH:" in *":$_cs_venv/bin:"*) ;; *) PATH="$_cs_venv/bin:$PATH" ;; esac
  export PATH
  if [ ! -f /opt/ros/jazzy/setup.bash ] || [ "${CASESCAN_USE_SYSTEM_ROS:-1}" = 0 ]; then
    # The PyPI wheels install ROS into the venv prefix: it is the underlay.
    case ":${AMENT_PREFIX_PATH:-}:" in *":$_cs_venv:"*) ;;
      *) AMENT_PREFIX_PATH="$_cs_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;; esac
    case ":${CMAKE_PREFIX_PATH:-}:" in *":$_cs_venv:"*) ;;
      *) CMAKE_PREFIX_PATH="$_cs_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}" ;; esac
    export AMENT_PREFIX_PATH CMAKE_PREFIX_PATH
  fi
fi
# DDS discovery stays on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export PYTHONUNBUFFERED=1
unset _cs_here _cs_venv
