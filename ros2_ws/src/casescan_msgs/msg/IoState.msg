# Full image of the scan cell's I/O module (paper Fig. 3), published on every change and at a
# steady rate.

uint8 STATE_DISARMED=0
uint8 STATE_ARMED=1
uint8 STATE_ACQUIRING=2
uint8 STATE_PAUSED=3
uint8 STATE_FAULT=4

uint8 FAULT_NONE=0
uint8 FAULT_SAFETY=1
uint8 FAULT_HEARTBEAT=2
uint8 FAULT_TRACKING=3
uint8 FAULT_PROTECTIVE_STOP=4
uint8 FAULT_TRIGGER_STUCK=5
uint8 FAULT_INJECTED=6

std_msgs/Header header

# State machine state (STATE_*) and its name.
uint8 state
string state_name

# Inputs from the robot controller: program running, scan segment active (the scan output),
# protective stop, heartbeat seen within the watchdog timeout.
bool robot_program_running
bool robot_scan_active
bool robot_protective_stop
bool robot_heartbeat_ok

# Input from the tracker: scanner tracked.
bool tracker_ok

# Safety circuit: door closed and light curtain clear.
bool safety_ok

# Operator arm switch.
bool armed

# Outputs: scanner acquisition trigger, scanner ready, tracker OK and fault to the robot.
bool scanner_trigger
bool scanner_ready
bool tracker_ok_to_robot
bool fault_to_robot

# Latched fault (FAULT_*), its cause in words, and whether the cause is still present.
uint8 fault
string fault_cause
bool fault_cause_present

# Number of state transitions since start; time the current state was entered.
uint32 transition_count
builtin_interfaces/Time state_since
