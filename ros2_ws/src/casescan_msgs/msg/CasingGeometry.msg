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

# Optional file of the real part: a mesh (STL, OBJ or PLY, m or mm, any placement: its axis
# is fitted) or a YAML section list (.yaml/.yml, casescan_planner.core.sections). The cone
# fields above are then the part's single-cone view (0 when it has none) and are ignored.
# Empty: the parametric cone above is the casing.
string mesh_file

# Parametric casing only: add the chemically milled features (ribs, bosses, pockets).
bool with_features

# Identity of the casing (casescan_planner.core.identity): its name, the SHA-256 of its
# content and what was hashed: "mesh file" (the file's bytes), "mesh" (vertex and face
# arrays), "parameters" (the fields above, features included) or "section list" (the
# definition below). A reader that builds the casing again checks its hash. Empty: not given.
string name
string sha256
string identity_source

# Mesh casing: the fitted file -> workpiece transform (4 x 4, row-major; rotation, the unit
# scale of m or mm files, translation), so a reader checks that its own fit of the file is
# the same. Empty for other casings.
float64[] mesh_transform

# Casing from a list of sections: its validated definition as canonical JSON (SI units,
# casescan_planner.core.sections); the fields above then hold its single-cone view (zeros
# when none exists). '' for other casings.
string sections
