# supervisor_node defaults (SI units; Table 11.2 of Xu & Tan 2016 where the book gives a value).
/**:
  ros__parameters:
    use_sim_time: true           # the plant publishes /clock
    sample_time: 0.0005          # [s] 2 kHz (Table 11.2)
    scheme: switching            # switching | monitoring (ch. 11, Table 11.3)
    contact_force: 0.0035        # [N] f0 (Table 11.2)
    grip_force: 0.02             # [N] f_grip (Table 11.2)
    hold_time: 2.7               # [s] (Table 11.2); 0 = hold until a release request
    approach_speed: 5.0e-5       # [m/s] v_r (not printed in the book; assumed)
    abort_speed: 1.0e-4          # [m/s]
    home_position: 0.0           # [m]
    max_travel: 2.5e-4           # [m] closing this far without contact aborts
    force_limit: 0.03            # [N] safety limit
    force_limit_samples: 2
    contact_samples: 2
    settle_tolerance: 0.002      # [N]
    settle_time: 0.02            # [s]
    home_tolerance: 1.0e-6       # [m]
    home_timeout: 0.5            # [s]
    lead_samples: 1              # set-points stamped up to this many samples ahead
    relay_topic: ""              # e.g. joint_states_sync: relay each sample after its set-points
    pair_timeout: 0.0            # [s] 0 = each sample steps with the force of its stamp; > 0: wall time to wait for it
    force_source: force_estimate # force_estimate | force
    liveness_timeout: 0.02       # [s] sample time the plant goes on past the newest controller_state / force -> abort
    liveness_first_timeout: 0.5  # [s] the same for a source not heard since this node started (its subscription still matching)
    feedback_rate: 10.0          # [Hz] Grasp action feedback (sample time)
    status_rate: 50.0            # [Hz] grasp_status rate besides every phase change
    recover_window: 0.5          # [s] wall time listening at start to reconstruct the phase
    recover_timeout: 15.0        # [s] wall, from the first sample: stop waiting for controller + observer
    auto_grasp: ""               # "" | switching | monitoring
    auto_grasp_time: -1.0        # [s] sample time the auto grasp starts at; < 0 = the first sample
    grasp_sequence: ""           # e.g. "switching, monitoring": one after the other, by sample time
    grasp_gap: 0.2               # [s] sample time at rest between the grasps of grasp_sequence
    grasp_schedule: ""           # e.g. "0.1: switching, 6.0: monitoring": grasps at sample times
