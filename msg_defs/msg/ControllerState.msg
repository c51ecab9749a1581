# Internals of one position-controller sample (SI units). Published by controller_node.
std_msgs/Header header
string algorithm              # pid | dsmc | iodsmc | mpoidsmc | mpdtsmc | dsmpc | force_pid
float64 reference             # set-point [m] (or [N] in force mode)
float64 measurement           # measured position [m] (or force [N])
float64 error                 # measurement - reference [m]
float64 sliding_variable      # s_k of the sliding function [m] (0 for PID)
float64 equivalent_control    # equivalent-control part of the command [V]
float64 switching_control     # switching (reaching-law) part of the command [V]
float64 disturbance_estimate  # lumped-disturbance estimate [m] (one-step delayed)
float64 command               # command sent to the plant [V], after limits
bool saturated                # the command hit an amplifier / controller limit
bool holding                  # watchdog, NaN reference or hold request: holding a safe command
bool hold_requested           # holding because the reference asked to (Reference.hold), not because of a fault
string status                 # short human-readable reason when holding, else empty
string joint                  # the joint of this state (a stage with several joints publishes one per joint and sample; empty: one joint)
