# Design geometry of a conical casing (a thin-walled truncated cone).
# Expressed in the workpiece frame: origin at the centre of the bottom rim, z up along the
# casing axis. The outer radius grows with height: r_outer(z) = bottom_radius + z * tan(cone_angle).

# Frame the geometry is expressed in (normally "workpiece").
string frame_id

# Outer radius at z = 0 (R0), m. Paper: 0.425.
float64 bottom_radius

# Axial height (H), m. Paper: 0.60.
float64 height

# Cone half-angle (beta), rad, 0 <= beta < pi/2. Paper: atan(1/8) = 7.125 deg.
float64 cone_angle

# Nominal wall thickness (design, normal to the wall, before chemical milling), m.
float64 wall_thickness

# Optional mesh of the real part (STL, OBJ or PLY, in metres, workpiece frame).
# Empty: the parametric cone above is the casing.
string mesh_file

# Parametric casing only: add the chemically milled features (ribs, bosses, pockets).
bool with_features
