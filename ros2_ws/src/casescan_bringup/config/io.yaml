# Parameters of the casescan I/O module node (casescan_io io_node), ROS 2 params-file format.
# Units: s, Hz. Ranges and meaning: docs/io.md. Use: ros2 run casescan_io io_node --ros-args
#   --params-file $(ros2 pkg prefix casescan_bringup)/share/casescan_bringup/config/io.yaml
/**/casescan_io:
  ros__parameters:
    switching_latency: 0.005      # s, commanded output change -> output change
    debounce: 0.002               # s, an input must hold a new level this long
    heartbeat_timeout: 5.0        # s, watchdog on io/robot/heartbeat. Simulated cell on a shared
                                  # 2-core machine: the simulator process can stall its heartbeat
                                  # for up to about 1 s (logged as 'robot heartbeat delayed');
                                  # a real controller link: 0.5 s or less
    require_heartbeat: true       # false: watchdog off (simulator without heartbeat)
    tracking_grace: 0.2           # s, tracking may be lost this long while acquiring
    tracking_loss_mode: pause     # pause | fault (after tracking_grace)
    trigger_feedback: false       # watch io/scanner/trigger_feedback for a stuck trigger
    trigger_stuck_timeout: 0.05   # s
    auto_arm: false               # arm switch on at start and through faults
    state_rate: 10.0              # Hz, steady io/state rate
    backend: ros                  # ros (topics) | modbus (Modbus/TCP module)
    modbus.host: 127.0.0.1
    modbus.port: 502
    modbus.device_id: 1
    modbus.poll_rate: 100.0       # Hz
    modbus.timeout: 0.2           # s
