# Grasp-hold-release supervisor status. Published by supervisor_node.
std_msgs/Header header
piezo_msgs/GraspPhase phase     # IDLE | CLOSING | CONTACT | HOLD | OPENING | OPEN | ABORTED
piezo_msgs/GraspScheme scheme   # SWITCHING | MONITORING
float64 time_in_phase           # [s]
float64 position_target         # current position set-point [m]
float64 force_target            # current force set-point [N] (NaN in position mode)
float64 force                   # force estimate used by the supervisor [N]
piezo_msgs/ControlMode control_mode  # POSITION | FORCE | HOLD
string event                    # last event, for people, e.g. "contact detected: f = 3.61 mN ..."
