# Controller model and gains for the ch. 6 piezo bimorph (Xu & Tan 2016, ch. 6: DSMC).
# SI units. The model section is ControllerModel.from_plant(load_preset("ch6_bimorph")):
# (6.30) and its exact ZOH at T = 4 ms (250 Hz), limits +-10 V (preset).
model:
  name: ch6_bimorph
  sample_time: 0.004
  continuous:
    num:
    - 114.1
    den:
    - 1.0
    - 126.8
    - 5943000.0
  arx:
    a:
    - 1.4716321331509588
    - 0.6021793225741616
    b:
    - 3.344914496250517e-05
    - 2.5565138581096214e-05
  limits:
    u_min: -10.0
    u_max: 10.0
  delay_steps: 0
  source: ControllerModel.from_plant(load_preset('ch6_bimorph'))
controllers:
  pid:
    # Book baseline (6.31) as incremental PID (7.58). Table 6.1 is missing; picked from a grid
    # as the PID whose 10 um step settles (5 %) in 90 ms, the book's PID set-point figure
    # (0.095 s, Table 6.2): K_I K_dc = 0.15 (K_dc = 19.20 um/V).
    kp: 0.0
    ki: 7812.9
    kd: 0.0
  dsmc:
    # ch. 6 (6.18)-(6.20): PI surface, Delta s = 0, switching lambda_S/d_bar sat(s/eps) with the
    # book's DSMC #2 lambda_S = 8e5 -> Ks = lambda_S / k_bar = 0.1325 um. lambda_P, lambda_I and
    # eps are missing (Table 6.1): lambda_P = 1, lambda_I = 0.5, eps = 0.1 um chosen. The book's
    # backward-Euler model (model: euler) gives 0.42 um RMSE on this plant (its 388 Hz mode
    # aliases at 250 Hz); the exact ZOH model is used.
    lambda_p: 1.0
    lambda_i: 0.5
    ks: 1.325e-7
    eps: 1.0e-7
    reaching: delta_s_zero
    model: zoh
  iodsmc:
    kp: 0.001
    ki: 0.0055
    kd: 0.001
    ks: 1.0e-8
    eps: 1.0e-6
    reaching: s_next_zero
    model: arx
  mpoidsmc:
    # ch. 5 law on the input-output state (the two-state observer of ch. 4/5 does not suit the
    # aliased 388 Hz mode at 250 Hz)
    g: 1.0
    k_i: 0.1111111111111111
    predictive: true
    horizon: 10
    weight: 5.0e-8
    model: arx
  dsmpc:
    kp: 0.001
    ki: 0.0055
    kd: 0.001
    ks: 0.0
    eps: 5.0e-6
    horizon: 10
    weight: 1.0e-11
    model: arx
experiment:
  chapter: 6
  plant: ch6_bimorph
  # Fig. 6.6: 1.25 Hz sinusoid; the range 7.97 um follows from Table 6.2 (0.118 um = 1.48 %)
  trajectory: {kind: sine, amplitude: 4.0e-6, frequency: 1.25}
  label: "sine 1.25 Hz, +-4 um"
  duration: 4.0
  settle: 0.4
  run: [pid, dsmc, iodsmc, mpoidsmc, dsmpc]
  # Table 6.2 (RMSE% 4.00 / 0.62 of 7.97 um): PID 0.319 um (derived), DSMC 0.049 um
  book_rmse_m: {pid: 3.19e-7, dsmc: 4.9e-8}
  book_max_error_m: {pid: 5.79e-7, dsmc: 1.18e-7}
