# plant_node: what the bringups choose (every parameter, its default, unit and range:
# `piezo-ros run plant_node --help`).
/**:
  ros__parameters:
    use_sim_time: false         # the plant is the time master: it publishes /clock
