# Controller model and gains for the ch. 11 gripper (Xu & Tan 2016, ch. 11, Table 11.2).
# SI units. Position: incremental PI-type DSMC (11.9); force: incremental PID (11.14).
# The model section is ControllerModel.from_plant(load_preset("ch11_gripper")) (the book's
# identified model is missing; the preset's second-order mode at 244 Hz, zeta 0.3).
model:
  name: ch11_gripper
  sample_time: 0.0005
  continuous:
    num:
    - 38.576902988002004
    den:
    - 1.0
    - 919.8583289710914
    - 2350387.0704930243
  arx:
    a:
    - -1.1828583460271387
    - 0.6313283643925456
    b:
    - 3.967084441169888e-06
    - 3.3936539703960378e-06
  limits:
    u_min: -2.0
    u_max: 10.0
  delay_steps: 0
  source: ControllerModel.from_plant(load_preset('ch11_gripper'))
controllers:
  dsmc:
    # Table 11.2: lambda_P = 4000, lambda_I = 1, lambda_S = 0.4 (um), eps = 7000 (um units of s)
    lambda_p: 4000.0
    lambda_i: 1.0
    ks: 4.0e-7
    eps: 7.0e-3
    reaching: s_next_zero
    model: zoh
  force_pid:
    # Table 11.2: K_P = 0.0010, K_I = 0.0030, K_D = 0.0006 V/mN -> V/N; e = f_r - f
    kp: 1.0
    ki: 3.0
    kd: 0.6
  pid:
    kp: 0.0
    ki: 4873.9         # K_I K_dc = 0.08, as for ch. 4
    kd: 0.0
