# controller_node defaults (SI units).
/**:
  ros__parameters:
    use_sim_time: true          # the plant publishes /clock
    algorithm: pid              # pid | dsmc | iodsmc | mpoidsmc | mpdtsmc | dsmpc
    gains: ""                   # YAML mapping overriding the gains from `config`
    force_algorithm: force_pid
    force_gains: ""
    config: ""                  # config/controller_*.yaml (model + gains); "" = model from `plant`
    plant: ch4_stage
    watchdog_periods: 100       # sample periods without a measurement before holding
    watchdog_min_timeout: 0.25  # [s] wall-time floor of the watchdog timeout
    watchdog_action: hold_last  # hold_last | safe_command
    safe_command: 0.0           # [V]
    stuck_samples: 0            # identical consecutive measurements = stuck sensor; 0 = off
    reference_buffer: 20000
