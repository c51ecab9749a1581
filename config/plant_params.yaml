# plant_node defaults (SI units). Used by config/bringup_*.yaml and `--params-file`.
/**:
  ros__parameters:
    plant: ch4_stage            # preset name (config/plant_<name>.yaml) or a YAML path
    mode: lockstep              # lockstep | free_running
    rate: 0.0                   # [Hz]; 0 = the plant description's sample time
    lockstep_timeout: 0.5       # [s] wall time to wait for a command before holding the last one
    latency_steps: 1            # free-running: a command for sample j is applied from tick j + 1 (match the controller's)
    seed: 0                     # sensor-noise seed
    publish_clock: true         # the plant is the time master
    joint_name: axis
    frame_id: stage
    max_samples: 0              # 0 = run until stopped
    status_period: 0.5          # [s] plant_status period (plus one message per event)
    safe_after_timeouts: 0      # 0 = hold the last command for ever
    safe_command: 0.0           # [V]
    wait_for_peers: true        # lock-step starts once a controller is connected
    wait_for_nodes: ""          # and these nodes are up, e.g. "controller_node,reference_node"
    wait_for_topics: ""         # and these topics have a publisher and a subscriber, e.g. "reference"
    wait_for_publishers: ""     # and these topics have a publisher, e.g. "recorder_node/ready"
