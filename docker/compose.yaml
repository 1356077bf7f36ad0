# The scan cell in containers: planner, simulator, I/O node and the recorder (MCAP).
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
  # The simulator runs off real time (scanner_sim.yaml: time_scale 0) and publishes /clock;
  # every other service follows it (use_sim_time:=true), so the bag has one time line.
  planner:
    <<: *casescan
    command: [ros2, run, casescan_planner, planner_node, --ros-args, -r, "__ns:=/casescan",
              --params-file, /ws/install/share/casescan_bringup/config/planner.yaml,
              -p, "use_sim_time:=true"]
  scanner_sim:
    <<: *casescan
    command: [ros2, run, casescan_scanner_sim, scanner_sim_node, --ros-args, -r,
              "__ns:=/casescan", --params-file,
              /ws/install/share/casescan_bringup/config/scanner_sim.yaml]
  io:
    <<: *casescan
    command: [ros2, run, casescan_io, io_node, --ros-args, -r, "__ns:=/casescan",
              --params-file, /ws/install/share/casescan_bringup/config/io.yaml,
              -p, "use_sim_time:=true"]
  record:
    # the project's recorder (the session topics, /clock, /tf, /tf_static and
    # robot_description); `ros2 bag record -s mcap --use-sim-time <topics>` works as well
    <<: *casescan
    volumes: ["./data:/data"]
    command: [ros2, run, casescan_bringup, recorder, --ros-args, -r, "__ns:=/casescan",
              -p, "bag_path:=/data/casescan_bag", -p, "use_sim_time:=true"]
