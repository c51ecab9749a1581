# Fused gripping-force estimate with its variance (SI units). Published by force_observer_node.
std_msgs/Header header
float64 force                 # fused estimate [N]
float64 variance              # variance of the fused estimate [N^2]
float64 model_force           # model-based estimate from position and command [N]
float64 sensor_force          # force-sensor reading [N] (NaN when absent)
bool contact                  # contact with the object detected
bool sensor_ok                # false when the force sensor is absent or flagged faulty
piezo_msgs/SensorFault sensor_fault  # NONE | ABSENT | STUCK | DRIFTING | OUTLIERS | NOT_FINITE
