# A second casescan cell (an example; the acceptance tests of issue 15 plan and scan in it).
# It differs from the default cell (config/cell.yaml) in the robot's side and distance, the
# tracker's place and height, and an obstacle: the robot stands on the -y side of the
# positioner, 2.2 m from its axis (default: -x side, 2.1 m), the tracker on the other side
# of the robot, 3.0 m high (default: 3.5 m), and a control cabinet stands beside the robot.
# Keys: docs/cells.md; every key but name is optional (the default cell's value).
name: "side cell"
angles: deg
robot:
  base_xyz: [0, -2.2, 0]           # m: the robot on the -y side
  base_yaw: 90                     # facing +y, toward the positioner
positioner:
  presentation:                    # world azimuths where the scanned wall is presented
    outer: 270                     # outer wall toward the robot (-y)
    inner: 90                      # inner wall: the far wall, seen from inside
tracker:
  xyz: [1.3, -1.9, 3.0]            # m: +x of the robot, lower than the default's 3.5 m
  look_at: [0, -0.3, 1.0]          # m: the viewing axis points here
obstacles:
  - {name: cabinet, center: [-1.3, -2.6, 0.9], size: [0.8, 0.6, 1.8]}   # robot controller
