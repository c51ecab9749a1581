# Command voltage at the plant's amplifier input (SI). Published by controller_node on <ns>/command.
# header.stamp: the stamp of the measurement (joint_states sample k, t_k) this command answers.
# A lock-step plant applies it over [t_k, t_k + T) only if the stamp is the sample it waits on;
# an older stamp (the plant timed out and moved on) updates the held value without advancing, so
# a late command never shifts the loop by a sample. Stamp zero = unstamped: the current sample.
# A free-running plant holds the newest command whatever its stamp (zero-order hold).
# A stage with one joint uses `data` and leaves `name` empty (so /ns/command.data selects it, as
# in a std_msgs/Float64 or a bag recorded before the joint arrays). A stage with several joints
# names them: `name` and `joint_data` per joint (`data` NaN); a command naming a subset of the
# joints leaves the others' held commands unchanged; an unknown name rejects the message.
std_msgs/Header header
float64 data                  # command voltage [V] of a one-joint stage (NaN when `name` is set)
string[] name                 # several joints: the joints commanded (as in joint_states)
float64[] joint_data          # several joints: command voltage [V] per joint, in the order of `name`
