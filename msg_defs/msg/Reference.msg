# Set-points of the named joints of a stage for one sample (SI units). Published on <ns>/reference
# by reference_node and supervisor_node, read by controller_node. Arrays are per joint, in the
# order of `name`; an empty array means "none" for every joint.
# header.stamp: the sample time the set-points are for (round(k T) ns, as the plant stamps).
std_msgs/Header header
string[] name                 # joint names (as in joint_states)
float64[] position            # position set-point [m] (NaN: none)
float64[] force               # force set-point [N]: finite -> force mode (an impedance law takes it as F_r beside the position)
bool[] hold                   # keep the last command constant from this stamp on (position and force ignored; the controller reports hold_requested)
