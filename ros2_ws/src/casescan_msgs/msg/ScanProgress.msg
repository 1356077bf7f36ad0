# Progress of a scan session as the simulator executes a plan (action feedback and sim/status).

uint8 STATE_IDLE=0
uint8 STATE_RUNNING=1
uint8 STATE_PROTECTIVE_STOP=2
uint8 STATE_SUCCEEDED=3
uint8 STATE_ABORTED=4
uint8 STATE_CANCELED=5

std_msgs/Header header
uint8 state

# Pose being moved to (index into ScanPlan.poses), number of poses, ring of that pose, and the
# kind of the current segment (ScanPlan.KIND_*).
uint32 pose_index
uint32 pose_count
uint32 ring_index
uint8 segment_kind

# Fraction of the plan's path done, 0..1.
float32 progress

# Simulated time since the start of execution, s.
float64 sim_time

# Points measured so far; scanner triggered now; scanner tracked now.
uint64 points
bool triggered
bool tracking

# Counts so far: tracking losses during scan segments, collisions, unreachable poses.
uint32 tracking_losses
uint32 collisions
uint32 unreachable

# Why the robot is stopped, or what happened last.
string message
