# A parametric multi-section casing for casescan: its wall as a list of sections.
# Read by casescan_planner.core.sections.ProfileCasing.from_yaml (format reference: the
# docstring of casescan_planner/core/sections.py). Workpiece frame: z up the axis from the
# bottom rim, r the distance from the axis. This file is the flanged two-section casing of
# issue 14 (also the generated test part `flanged_two_section`).
name: flanged two-section casing   # required: the casing's name in plans and reports
units: m                           # m (default) or mm: every length in this file
wall_thickness: 0.005              # default wall thickness, normal to the wall
flip: false                        # true: turn the finished part upside down
sections:                          # bottom to top; each starts where the previous ended
  - name: cone                     # optional, default 'section <k>'
    kind: cone                     # cone or cylinder
    height: 0.30                   # axial length, > 0
    outer_radius: 0.40             # outer radius at the section's bottom ...
    half_angle_deg: 10.0           # ... and its half-angle (< 0: narrows upward);
                                   # or outer_radius: [bottom, top] without the angle
    # wall_thickness: 0.005        # optional, overrides the default for this section
  - name: cylinder
    kind: cylinder
    height: 0.25                   # no outer_radius: continues from the cone's top radius
flanges:                           # optional; each lies within one section
  - name: bottom flange
    at: bottom                     # bottom, top, or the z of its lower face (m)
    thickness: 0.012               # axial
    outer_radius: 0.45             # outward flange; an inward one gives inner_radius
  - name: top flange
    at: top
    thickness: 0.012
    outer_radius: 0.50
