# Configuration of the casescan session runner (`ros2 run casescan_bringup session`).
# Plain YAML (not a ROS params file). Command-line options override the `session` entries.
# SI units: m, rad, s, points/s.
session:
  namespace: /casescan
  out: casescan_sessions        # sessions are written to <out>/<date>_<time>/
  casing: paper                 # an entry of `casings` below
  method: model                 # planner method: paper | model | optimized
  surfaces: both                # outer | inner | both
  cell_file: ''                 # cell file (YAML, docs/cells.md) of planner and simulator; '' = default cell
  # Below the scanner's 480,000 points/s to keep the bag small (20 bytes per point).
  point_rate: 60000.0
  time_scale: 0.0               # 0 = as fast as possible, 1 = real time
  start_index: 0                # first pose of the plan to run (resume)
  max_restarts: 2               # simulator deaths survived: restart it, resume the goal
  startup_timeout: 60.0         # s for every node to appear in the graph
  plan_timeout: 120.0           # s for the planner to answer plan_scan
  stop_timeout: 20.0            # s for a process to exit on SIGTERM
  fault_timeout: 30.0           # s a protective stop (I/O fault) may last before the session fails
  drain_timeout: 30.0           # s for the recorder to receive everything published
  speed: 0.04                   # scanning speed v, m/s (paper)
  adjust_time: 0.5              # posture adjustment time t, s (paper)
  compensate_overlap: true      # repeated-area compensation (paper Eq. 16-17)
  deflection_margin: 0.0        # method model: margin below the largest gamma, rad
  report:
    spacing: 0.001
    tolerance: 0.001
    cell: 0.005
  recorder:
    flush_period: 0.5
    # min_free_bytes: bytes the recorder keeps free on the bag's disk; below, it closes the
    # bag and the session stops with "the disk is full" (default and reasoning:
    # docs/parameters/recorder.md)
  # Node processes: package, executable, node name, params file in this folder.
  nodes:
    planner: {package: casescan_planner, executable: planner_node, name: casescan_planner,
              params_file: planner.yaml}
    io: {package: casescan_io, executable: io_node, name: casescan_io, params_file: io.yaml}
    sim: {package: casescan_scanner_sim, executable: scanner_sim_node,
          name: casescan_scanner_sim, params_file: scanner_sim.yaml}

casings:
  paper:                        # the paper's casing (Fig. 6-7)
    bottom_radius: 0.425
    height: 0.60
    cone_angle: 0.12435499454676144   # atan(1/8) = 7.125 deg
    wall_thickness: 0.004
    with_features: true
  small:                        # the paper's cone cut to half height: quick sessions, tests
    bottom_radius: 0.425
    height: 0.30
    cone_angle: 0.12435499454676144
    wall_thickness: 0.004
    with_features: false

scanner:                        # MetraSCAN 3D class, paper Table 1
  standoff: 0.30
  standoff_min: 0.20
  standoff_max: 0.40
  field_width: 0.25
  field_height: 0.275
  fan_angle: 0.7853981633974483       # 45 deg
  sector_angle: 0.8726646259971648    # 50 deg
  accuracy: 3.0e-5
