# Why the force observer does not trust the force sensor. An enumeration: the constants are the
# values of `id`.
uint8 NONE = 0       # trusted
uint8 ABSENT = 1     # no force sensor in the graph
uint8 STUCK = 2      # the reading does not change
uint8 DRIFTING = 3   # the reading drifts away from the model estimate
uint8 OUTLIERS = 4   # too many readings far from the model estimate
uint8 NOT_FINITE = 5 # the reading is NaN or infinite
uint8 id
