# Command voltage at the plant's amplifier input (SI). Published by controller_node on <ns>/command.
# header.stamp: the stamp of the measurement (joint_states sample k, t_k) this command answers.
# A lock-step plant applies it over [t_k, t_k + T) only if the stamp is the sample it waits on;
# an older stamp (the plant timed out and moved on) updates the held value without advancing, so
# a late command never shifts the loop by a sample. Stamp zero = unstamped: the current sample.
# A free-running plant holds the newest command whatever its stamp (zero-order hold).
std_msgs/Header header
float64 data                  # command voltage [V] (named as std_msgs/Float64's, so /ns/command.data selects it in either)
