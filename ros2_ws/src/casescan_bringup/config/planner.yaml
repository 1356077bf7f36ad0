# Parameters of the casescan_planner node: the paper's casing, scanner and motion
# (Li et al., Appl. Sci. 2023, 13, 6162, sections 2-4), SI units (m, rad, s).
# Usage: ros2 run casescan_planner planner_node --ros-args --params-file planner.yaml
/**:
  ros__parameters:
    frame_id: workpiece
    casing:
      bottom_radius: 0.425          # R0, m
      height: 0.60                  # H, m
      cone_angle: 0.12435499454676144   # beta = atan(1/8) = 7.125 deg
      wall_thickness: 0.004         # nominal wall, m (milled pockets 2 mm, bosses 8 mm)
      mesh_file: ''                 # '' = parametric cone
      with_features: true
    scanner:                        # MetraSCAN 3D (paper Table 1, section 3.2)
      standoff: 0.30
      standoff_min: 0.20
      standoff_max: 0.40
      field_width: 0.25
      field_height: 0.275
      fan_angle: 0.7853981633974483     # alpha = 45 deg
      sector_angle: 0.8726646259971648  # theta = 50 deg
    motion:
      speed: 0.04                   # v, m/s
      adjust_time: 0.5              # t, s per posture adjustment
    plan:
      method: paper                 # gammas of Table 4 (after compensation)
      deflection_angles: [0.09599310885968812, 0.10471975511965977, 0.11344640137963143]
      deflection_margin: 0.0
      compensate_overlap: true      # Eq. 16-17
      surfaces: both                # outer (the paper) + inner (wall thickness measurable)
    export:
      rapid_file: ''                # e.g. /tmp/casescan_scan.mod
