# One transition of the I/O module's state machine.

std_msgs/Header header

# Sequence number of the transition (1, 2, ...) and the states (IoState.STATE_*) it joins.
uint32 sequence
uint8 from_state
uint8 to_state
string from_name
string to_name

# What caused it, in words (e.g. "safety circuit opened", "operator armed").
string cause

# Fault latched by this transition (IoState.FAULT_*), FAULT_NONE if none.
uint8 fault
