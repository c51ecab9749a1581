# Phase of the grasp-hold-release task (Xu & Tan 2016, ch. 11, phases I/II/III of (11.15)).
# An enumeration: the constants are the values of `id`.
uint8 IDLE = 0       # no grasp requested yet; position control at home
uint8 CLOSING = 1    # phase I: tips approach at v_r under position control
uint8 CONTACT = 2    # f >= f0 seen: force being established (switching) or still ramping (monitoring)
uint8 HOLD = 3       # gripping force f_grip held for the hold time
uint8 OPENING = 4    # phase III: tips move away at v_r under position control
uint8 OPEN = 5       # back home after a completed grasp
uint8 ABORTED = 6    # back home after an abort
uint8 id
