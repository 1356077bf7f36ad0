#!/usr/bin/env bash
# Run the whole casescan test suite: lint, every package's tests and the system tests.
# Expects the environment of setup.sh. Fails if any process started by the tests survives.
#   tools/run_tests.sh               everything
#   tools/run_tests.sh --lint-only   flake8 + pydocstyle only
#   tools/run_tests.sh -- ARGS       extra pytest arguments (e.g. -k planner)
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
: "${ROS_AUTOMATIC_DISCOVERY_RANGE:=LOCALHOST}"
export ROS_AUTOMATIC_DISCOVERY_RANGE

if [ "${1:-}" = "--lint-only" ]; then
  exec python -m pytest -q tests/test_lint.py
fi
[ "${1:-}" = "--" ] && shift

stray() { pgrep -f "$ROOT/ros2_ws/install/" || true; }
before="$(stray)"
python -m pytest -q -ra "$@"
rc=$?
sleep 0.5
left=""
for pid in $(stray); do
  case " $before " in *" $pid "*) ;; *) left="$left $pid" ;; esac
done
if [ -n "$left" ]; then
  echo "error: processes left behind by the tests:" >&2
  ps -o pid,args -p ${left// /,} >&2 || true
  kill -TERM $left 2>/dev/null; sleep 2; kill -KILL $left 2>/dev/null
  [ $rc -eq 0 ] && rc=1
fi
# pytest exit 5 = no tests collected: that is a failure here.
exit $rc
