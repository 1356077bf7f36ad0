#!/usr/bin/env bash
# make demo: a whole simulated scan session of the paper's casing (outer and inner walls),
# recorded as a rosbag2 (MCAP) with its coverage and wall-thickness report.
# Expects the environment of setup.sh. Options go to the session runner, e.g.
#   tools/demo.sh --method paper --point-rate 30000
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
: "${ROS_AUTOMATIC_DISCOVERY_RANGE:=LOCALHOST}"
: "${ROS_DOMAIN_ID:=$(( ($$ % 90) + 5 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE ROS_DOMAIN_ID
OUT="${CASESCAN_DEMO_OUT:-$ROOT/demo_output}/$(date +%Y%m%d_%H%M%S)"
METHOD="${CASESCAN_DEMO_METHOD:-optimized}"
echo "casescan demo: paper casing, outer + inner walls, method $METHOD, ROS_DOMAIN_ID $ROS_DOMAIN_ID -> $OUT"
start=$(date +%s)
"$ROOT/ros2_ws/install/casescan_bringup/lib/casescan_bringup/session" \
  --casing paper --surfaces both --method "$METHOD" --out "$OUT" "$@"
echo "demo finished in $(( $(date +%s) - start )) s wall time"
echo "bag:    $OUT/bag"
echo "report: $OUT/report (report.md, summary.json, figures)"
