# Grasp-hold-release supervisor status. Published by supervisor_node.
std_msgs/Header header
string phase                  # idle | closing | contact | hold | opening | open | aborted
string scheme                 # switching | monitoring
float64 time_in_phase         # [s]
float64 position_target       # current position set-point [m]
float64 force_target          # current force set-point [N] (NaN in position mode)
float64 force                 # force estimate used by the supervisor [N]
string control_mode           # position | force
string event                  # last event, e.g. "contact detected", "abort: force 0.031 N > limit"
