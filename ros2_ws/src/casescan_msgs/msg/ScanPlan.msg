# A complete scan plan: the ordered scanner poses with the kind of motion into each pose.
# Poses are scanner TCP poses (optical convention: z along the viewing direction, toward the
# surface) in header.frame_id, normally "workpiece".
# Segment i is the motion from poses[i-1] to poses[i]; segment 0 is the approach to poses[0].

uint8 KIND_SCAN=0
uint8 KIND_ADJUST=1
uint8 KIND_RISE=2
uint8 KIND_APPROACH=3
uint8 KIND_RETREAT=4

std_msgs/Header header

# Planning method: "paper", "model" or "optimized".
string method

CasingGeometry casing
ScannerModel scanner

# Linear scanning speed v, m/s [0.04]; duration of one posture adjustment t, s [0.5].
float64 speed
float64 adjust_time

ScanRing[] rings

# Scanner poses, m and unit quaternion (x, y, z, w), in header.frame_id.
geometry_msgs/Pose[] poses

# Per pose (same length as poses): kind of the motion into it (KIND_*), whether the scanner
# trigger is high during that motion, and the ring it belongs to (index into rings).
uint8[] segment_kinds
bool[] trigger
uint32[] ring_index

# Positioner (turntable / hexapod) yaw about the workpiece z axis during the motion into each
# pose, rad. Empty: the positioner does not move.
float64[] positioner_yaw

# Totals: scan path length (sum of scan moves), rise length, total path Q = scan + rise, m;
# posture adjustments N; estimated duration T = Q / v + N * t, s.
float64 scan_length
float64 rise_length
float64 path_length
uint32 posture_count
float64 estimated_duration

# Identity of the cell the plan was made and verified for: the cell's name and the SHA-256 of
# its normalised description (casescan_planner.core.cell, docs/cells.md). Empty: a plan not
# made for a cell (methods "paper", "model"), which runs in any cell.
string cell_name
string cell_sha256

# Surfaces the plan leaves out, one line each: section, extent and the reason (e.g. the bore
# is too narrow for the scanner, the part stands on that face). Empty: everything planned.
string[] left_out
