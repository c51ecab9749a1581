# reference_node defaults (SI units).
/**:
  ros__parameters:
    use_sim_time: true
    kind: sine                  # sine | triangle | step | ramp | multisine | csv
    params: "{amplitude: 1.0e-5, frequency: 2.0, offset: 1.0e-5}"   # generator parameters [m, Hz, s]
    signal: position            # position | force
    lead_time: 0.005            # [s]
    rate: 0.0                   # [Hz]; 0 = the plant's sample rate
    plant: ch4_stage
    time_source: clock          # clock | wall
    duration: 0.0               # [s]; 0 = never stop
    joint_name: axis
