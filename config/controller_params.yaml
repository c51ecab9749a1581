# controller_node defaults (SI units).
/**:
  ros__parameters:
    use_sim_time: true          # the plant publishes /clock
    algorithm: pid              # pid | dsmc | iodsmc | mpoidsmc | mpdtsmc | dsmpc | ff | mracpe | adsmgic
    gains:                      # YAML mappings per algorithm; "" = `config` or the algorithm's defaults
      pid: ""                   # e.g. "{kp: 0.0, ki: 4000.0, kd: 0.0}" [V/m]
      dsmc: ""
      iodsmc: ""
      mpoidsmc: ""
      mpdtsmc: ""
      dsmpc: ""
      ff: ""
      mracpe: ""
      adsmgic: ""
      force_pid: ""             # [V/N]; needed before force set-points are accepted
    # (a string `gains: "{...}"` given inline, e.g. in a bringup file, is the start-up
    #  shorthand for `algorithm`; gains.<algorithm> wins key by key)
    force_algorithm: force_pid
    force_gains: ""             # start-up shorthand for force_algorithm
    config: ""                  # config/controller_*.yaml (model + gains); "" = model from `plant`
    plant: ch4_stage
    watchdog_periods: 100       # sample periods without a measurement before holding
    watchdog_min_timeout: 0.25  # [s] wall-time floor of the watchdog timeout
    watchdog_action: hold_last  # hold_last | safe_command
    safe_command: 0.0           # [V]
    stuck_samples: 0            # identical consecutive measurements = stuck sensor; 0 = off
    reference_buffer: 20000
    sync_inputs: false          # lock-step: sample k waits for the set-point of k+1 and the force estimate of t_k
    latency_steps: 0            # the plant applies each command this many samples late (free-running plant: 1)
    guard_periods: 0            # divergence guard window [samples]; 0 = off
    guard_limit_fraction: 0.5   # share of the window at a command limit that trips it
    guard_travel_min: 0.0       # [m] travel watched; equal ends = from the model
    guard_travel_max: 0.0       # [m]
    guard_reset: 0              # change it to clear a tripped guard
    position_limit: 1.0e-3      # [m] |set-point| above this is rejected
    force_limit: 1.0            # [N]
