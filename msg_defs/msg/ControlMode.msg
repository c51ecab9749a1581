# What the supervisor asks the controller to do this sample. An enumeration: the constants are
# the values of `id`.
uint8 POSITION = 0   # track the position set-point (incremental DSMC (11.9))
uint8 FORCE = 1      # track the force set-point (incremental force PID (11.14))
uint8 HOLD = 2       # keep the last command constant (monitoring scheme's hold)
uint8 id
