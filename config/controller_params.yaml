# controller_node: what the bringups choose (every parameter, its default, unit and range:
# `piezo-ros run controller_node --help`; the defaults live in the node's declarations and
# the gains' in the control cores).
/**:
  ros__parameters:
    use_sim_time: true          # the plant publishes /clock
