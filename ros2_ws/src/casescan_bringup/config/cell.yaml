# The default casescan cell (casescan_planner.core.cell.default_cell), written by
#   python -m casescan_planner.core.cell --write-default FILE
# Do not edit: a test checks that this file is current. Copy it to describe your cell
# (keys: docs/cells.md); every key but name is optional (the default cell's value).
name: "default cell"
angles: deg                             # unit of every angle in this file (rad or deg)
robot:
  model: ABB IRB 6700-200/2.60          # one of ['ABB IRB 6700-200/2.60']
  base_xyz: [-2.1, 0, 0]                # m: base_link origin in the world (floor, z up)
  base_yaw: 0                           # about the world z axis
positioner:
  kind: hexapod_turntable               # hexapod holding a turntable (the casing sits on it)
  base_xyz: [0, 0, 0]                   # m: hexapod base frame on the floor
  base_yaw: 0
  top_height: 0.49                      # m: turntable top face above the base (nominal pose)
  pose: [0, 0, 0, 0, 0, 0]              # hexapod offset of the top: x y z (m), roll pitch yaw
  turntable:                            # the yaw axis that turns the casing
    limits: unlimited                   # [lower, upper], or unlimited
    speed: 30                           # per s
    accel: 120                          # per s^2
    home: 0                             # yaw when a plan gives none
  presentation:                         # world azimuths where the scanned wall is presented
    outer: 180                          # outer-wall patches (toward the robot)
    inner: 0                            # inner-wall patches (the far wall)
  geometry:                             # body sizes, m (collision model)
    base_radius: 0.5
    base_thickness: 0.08
    platform_radius: 0.34
    platform_thickness: 0.06
    leg_radius: 0.045
    leg_spread: 15
    table_radius: 0.3
    table_thickness: 0.1
    fixture_radius: 0.421
    fixture_post: 0.06
    fixture_bar: 0.08
    fixture_bar_thickness: 0.04
fixture:
  height: 0.16                          # m: turntable top -> casing bottom (workpiece origin)
scanner:
  mount: {xyz: [0, -0.05, 0.135], rpy: [90, 0, 0]} # tool0 -> scanner optical frame
  tcp: {xyz: [0, 0, 0], rpy: [0, 0, 0]} # scanner -> TCP of the robot program
  mass: 1.5                             # kg, scanner + bracket (RAPID tooldata)
  cog: [0, -0.05, 0.1]                  # m, centre of gravity in tool0
tracker:
  xyz: [-1.4141327413103868, 1.6852977748617517, 3.5] # m: tracker origin (camera bar centre)
  look_at: [-0.3, 0, 1]                 # m: the viewing axis points here
  near: 1.5                             # m: working volume along the viewing axis
  far: 4
  half_angle_h: 25                      # field of view half-angles
  half_angle_v: 20
  baseline: 0.7                         # m between the two cameras
  min_targets: 4                        # targets in view needed to track the scanner
  body:                                 # sizes of the camera bar and tripod, m
    bar_length: 1
    bar_height: 0.14
    bar_depth: 0.16
    tripod_radius: 0.55
    leg_radius: 0.02
clearance: 0.02                         # m: collision margin the planner keeps
obstacles: []                           # boxes {name, center, size, rpy}, meshes {name, mesh, xyz, rpy}
controller:                             # names in the robot program (RAPID)
  module: CasescanScan
  tool: tScanner
  work_object: wCasing
  scan_signal: doScanTrigger
  positioner_unit: STN1
  positioner_axis: a
