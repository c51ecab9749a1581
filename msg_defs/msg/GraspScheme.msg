# Grasp scheme compared in Xu & Tan (2016), Table 11.3. An enumeration: the constants are the
# values of `id`.
uint8 DEFAULT = 0     # in a goal: the supervisor's configured scheme
uint8 SWITCHING = 1   # position/force switching: DSMC in phases I/III, incremental force PID in II
uint8 MONITORING = 2  # position control with force monitoring: constant command once f_grip is reached
uint8 id
