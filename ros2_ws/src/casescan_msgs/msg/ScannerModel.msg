# Laser line scanner (MetraSCAN 3D class) as the planner and the simulator model it.
# Lengths in m, angles in rad, rates in 1/s. Defaults in brackets are the paper's Table 1.

# Best working distance AW along the viewing axis, m [0.30].
float64 standoff

# Nearest and farthest measurable distance along a laser ray, m [0.20, 0.40].
float64 standoff_min
float64 standoff_max

# Field of view at the standoff: transverse width, m [0.25], and vertical height along the
# casing generatrix, m [0.275].
float64 field_width
float64 field_height

# Field angles: transverse fan angle alpha, rad [45 deg]; vertical sector angle theta, rad [50 deg].
float64 fan_angle
float64 sector_angle

# Measurement noise, 1 sigma along the ray, m [3e-5].
float64 accuracy

# Measurement rate, points/s [480000].
float64 point_rate
