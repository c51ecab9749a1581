# controller_node parameters of the XY stage (bringup_xy_stage.yaml): one DSMC core per joint,
# each designed on its own joint's model (ControllerModel.from_plant of config/plant_xy_stage.yaml,
# the exact ZOH of that axis), with the gains shared. SI units (m, V, s).
/**:
  ros__parameters:
    use_sim_time: true          # the plant publishes /clock
    algorithm: dsmc
    # ch. 6 law (6.18)-(6.20), as config/controller_ch4.yaml for the ch. 4 stage: PI surface,
    # Delta s = 0, switching Ks sat(s/eps) on the joint's exact ZOH model
    gains.dsmc.lambda_p: 1.0
    gains.dsmc.lambda_i: 1.0
    gains.dsmc.ks: 2.0e-8       # [m] switching gain (20 nm)
    gains.dsmc.eps: 1.0e-8      # [m] boundary layer of s
    gains.dsmc.reaching: delta_s_zero
    gains.dsmc.model: zoh
