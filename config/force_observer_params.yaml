# force_observer_node defaults (SI units). Used by config/bringup_gripper.yaml and `--params-file`.
/**:
  ros__parameters:
    use_sim_time: true           # the plant publishes /clock
    plant: ch11_gripper          # free-motion model, tip stiffness 1/s_p and sensor sigma come from it
    tip_stiffness: 0.0           # [N/m] 1/s_p of (10.42); 0 = the plant's contact.tip_stiffness
    inverse_dynamics: true       # full G^-1 of (10.42) from the plant's slowest complex pole pair
    pair_timeout: 0.0            # [s] 0 = a sample waits for the force reading of its stamp; > 0: wall time to wait
    force_sensor: true           # false = model-based estimate only
    sensor_std: 0.0              # [N] 1-sigma sensor noise; 0 = the plant's (book: 3 sigma 1.501 mN)
    model_std: 0.003             # [N] 1-sigma error of the model estimate (hysteresis, creep)
    contact_force: 0.0035        # [N] f0, Table 11.2
    release_force: 0.0015        # [N]
    contact_samples: 3
    bias_time_constant: 0.2      # [s] out-of-contact learning of the lumped model bias
    bias_lookback: 0.1           # [s] on contact the bias rolls back this far
    stuck_samples: 40            # identical readings that flag a stuck sensor
    outlier_sigma: 8.0           # rejection threshold in sensor sigmas
    outlier_count: 5             # rejections within fault_window that flag the sensor
    outlier_clear_samples: 20    # consecutive accepted readings that clear the outlier flag
    fault_window: 400            # [samples]
    drift_time_constant: 0.2     # [s]
    drift_limit: 0.0015          # [N] sensor-model residual that flags drift out of contact
    drift_limit_contact: 0.006   # [N] ... in contact
    fault_hold_samples: 400      # [samples] a fault stays flagged this long after its last evidence
