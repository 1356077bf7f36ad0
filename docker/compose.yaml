# The scan cell in containers: planner, simulator, I/O node and ros2 bag record (MCAP).
#   docker compose -f docker/compose.yaml up --build
# All services share the host network and IPC so that DDS discovery stays on this machine.
x-casescan: &casescan
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: casescan:jazzy
  network_mode: host
  ipc: host
  environment:
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST

services:
  planner:
    <<: *casescan
    command: [ros2, run, casescan_planner, planner_node, --ros-args, -r, "__ns:=/casescan",
              --params-file, /ws/install/share/casescan_bringup/config/planner.yaml]
  scanner_sim:
    <<: *casescan
    command: [ros2, run, casescan_scanner_sim, scanner_sim_node, --ros-args, -r,
              "__ns:=/casescan", --params-file,
              /ws/install/share/casescan_bringup/config/scanner_sim.yaml]
  io:
    <<: *casescan
    command: [ros2, run, casescan_io, io_node, --ros-args, -r, "__ns:=/casescan",
              --params-file, /ws/install/share/casescan_bringup/config/io.yaml]
  record:
    <<: *casescan
    volumes: ["./data:/data"]
    command: [ros2, bag, record, -s, mcap, -o, /data/casescan_bag,
              /casescan/scan_plan, /casescan/scan_path, /casescan/scan_path_markers,
              /casescan/points, /casescan/scanner_pose, /casescan/joint_states,
              /casescan/sim/status, /casescan/io/state, /casescan/io/events,
              /casescan/io/scanner/trigger, /clock]
