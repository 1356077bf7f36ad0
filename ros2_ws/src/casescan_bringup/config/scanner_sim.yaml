# Parameters of casescan_scanner_sim (scanner_sim_node) for the demo session.
# SI units (m, rad, s). The cell (robot, positioner, tracker, scanner mount, obstacles) is a
# cell file (docs/cells.md): cell_file '' is the default cell, config/cell.yaml.
/**/casescan_scanner_sim:
  ros__parameters:
    time_scale: 0.0              # 1 = real time, k = k x real time, 0 = as fast as possible
    trigger_source: io           # io: the io node's io/scanner/trigger; plan: standalone
    wait_for_ready: true         # io mode: hold the robot while the io module is DISARMED
    trigger_wait: 0.5            # io mode, faster than real time: hold sim time at a scan move's start until the trigger rises (s, wall)
    frame_rate: 60.0             # Hz (the tracker's rate)
    point_rate: 60000.0          # measurements/s (the scanner can do 480000)
    points_qos_depth: 1000       # reliable, keep-last: a reader that falls this many clouds
                                 # behind loses the oldest (the simulator outruns real time)
    noise: true
    collision_margin: 0.005      # m
    collision_stride: 6          # frames between collision checks (and every segment end)
    heartbeat_rate: 10.0         # Hz (simulated time)
    positioner:
      mode: follow               # plans without positioner_yaw: follow (the turntable presents
                                 # each scan move to the robot, turning during adjustments,
                                 # rises and approaches only) or fixed (the paper's set-up)
    unreachable: skip            # skip: leave unreachable poses and the scan moves touching
                                 # them out, retreat/approach around them, report them; abort
    tracker_stride: 3            # frames between tracker line-of-sight tests (volume and
                                 # facing every frame)
    batch_frames: 30             # frames per batch (IK, tracker, laser)
    state_rate: 60.0             # Hz (simulated time): scanner_pose, joint_states; 0 = every
                                 # frame
    feedback_rate: 4.0           # Hz (wall)
    transit_speed: 0.25          # m/s, rises / approach / retreat
    accel: 0.5                   # m/s^2 (paper section 4.2)
    frame_id: workpiece
    seed: 1
    snapshot_dir: /tmp/casescan_snapshots
    casing:                      # the casing and the scanner come with each plan
      mesh_spacing: 0.01
    cell_file: ''                # '' = the default cell (config/cell.yaml); or a cell file
    tracker:                     # measurement noise (the volume and min_targets: cell file)
      sigma_position: 3.0e-5     # m
      sigma_orientation: 5.0e-6  # rad
