# One ring of an annular scan path: a polygon of tangent linear moves around the casing at
# one height, joined by posture adjustments (paper section 3.2).

uint8 SURFACE_OUTER=0
uint8 SURFACE_INNER=1
uint8 SURFACE_FACE=2

# Ring number in scan order, 0-based.
uint32 index

# What this ring scans: a wall (SURFACE_OUTER, SURFACE_INNER) or a radial face of the wall
# section (SURFACE_FACE: flange faces, steps, end rims; the scanner looks along the axis).
uint8 surface

# Height of the ring's scan line on the casing wall (H_i, or H_iv with overlap compensation),
# workpiece frame z, m.
float64 height

# Casing wall radius at that height (R_i or R_iv), m.
float64 radius

# Radius of the offset circle the polygon is circumscribed about: radius +/- standoff, m.
float64 path_radius

# Deflection angle gamma between consecutive posture adjustments, rad.
float64 deflection_angle

# Number of posture adjustments (linear moves) of this ring, n.
uint32 postures

# Length of the linear scan moves of this ring, m.
float64 scan_length

# Length of the rise from the previous ring to this one (0 for the first ring), m.
float64 rise_length

# Poses of this ring: plan.poses[first_pose : first_pose + pose_count].
uint32 first_pose
uint32 pose_count

# Viewing distance AW of this ring along the wall normal, m (a plan may view rings from
# different distances; path_radius and the scanner height follow it). 0: not given.
float64 standoff

# Segment of the casing's wall profile this ring scans (index into the profile's segments,
# see casescan_planner.core.profile); -1: the casing's single cone (the paper's rings).
int32 segment

# Name of the section the ring belongs to (e.g. "cone", "top flange"); '' for -1 above.
string section
