# Controller model and gains for the ch. 5 stage (Xu & Tan 2016, ch. 5: MPOIDSMC/OIDSMC; same stage as ch. 4).
# SI units (m, m/s, V, s). Read with piezo_ros.control.load_controller_config; the controller
# node takes `controllers.<algorithm>` as the gains of that algorithm; `variants` and
# `experiment` are what `make bench-control` runs (docs/control.md).
# The model section is ControllerModel.from_plant(load_preset("ch4_stage")): (4.76) and its
# exact ZOH at T = 0.5 ms, limits -2 .. 10 V at the D/A.
model:
  name: ch4_stage
  sample_time: 0.0005
  continuous:
    num:
    - 58.760000000000005
    den:
    - 1.0
    - 183.7
    - 10760000.0
  arx:
    a:
    - 0.13109609354929197
    - 0.9122419755792168
    b:
    - 5.67316076433011e-06
    - 5.4854400676207504e-06
  limits:
    u_min: -2.0
    u_max: 10.0
  delay_steps: 0
  source: ControllerModel.from_plant(load_preset('ch4_stage'))
controllers:
  pid:
    # Book baseline law (7.58). No PID is given in ch. 4; tuned like the book's ch. 7 PID
    # ("quicker response without overshoot"): the fastest of a grid with <= 2 % overshoot on a
    # 10 um step (5 % settling 25 ms): pure integral action, K_I K_dc = 0.08.
    kp: 0.0
    ki: 14649.4
    kd: 0.0
  dsmc:
    # ch. 6 law (6.18)-(6.20): PI surface, Delta s = 0, switching Ks sat(s/eps)
    # on the exact ZOH of (4.76). lambda_P/lambda_A = 0.5 per sample.
    lambda_p: 1.0
    lambda_i: 1.0
    ks: 2.0e-8          # [m] switching gain (20 nm)
    eps: 1.0e-8         # [m] boundary layer of s
    reaching: delta_s_zero
    model: zoh
  iodsmc:
    # ch. 7 law (7.36)+(7.49): incremental PID surface with the ch. 8 PID ratios (8.17),
    # s_{k+1} = 0; eps = 1 um as in ch. 7 ("boundary layer thickness = 1").
    kp: 0.001
    ki: 0.0055
    kd: 0.001
    ks: 1.0e-8
    eps: 1.0e-6
    reaching: s_next_zero
    model: arx
  mpoidsmc:
    # ch. 5: G = 1, lambda_u2 = 0.9 -> K_I = 0.1111 (5.54); N = 10; w tuned in SI (the book's
    # w = 2e5 has unknown units, digest ch. 4-5 sec. 6.5): 5e-8 reproduces the book's
    # OIDSMC -> MPOIDSMC RMS reduction (-60 %) on this plant.
    g: 1.0
    k_i: 0.1111111111111111
    predictive: true
    horizon: 10
    weight: 5.0e-8
    observer_poles: [-0.15, -0.15]
    model: observer
  mpdtsmc:
    # ch. 4 book design: lambda_u = 0.2, lambda_v = 0.4 -> G, K_I (4.78); N = 12,
    # lambda = 1e19 um-units = 1e7 SI; observer poles (-0.15, -0.15) "as designed".
    g: [344418.5, 10000.0]
    k_i: [20293358.5, 1.0]
    predictive: true
    horizon: 12
    weight: 1.0e7
    ks: [1.0e-6, 5.0e-5]     # DTSMC only: book Ks = [1, 50] um, um/s
    delta: 100.0             # DTSMC only: book delta = 1e8 (um units)
    observer_poles: [-0.15, -0.15]
  dsmpc:
    # ch. 8: the ch. 8 DSMC (Delta s = 0) + predictive first move (8.59), N_h = 10;
    # w tuned in SI (book 5e5 in unknown units).
    kp: 0.001
    ki: 0.0055
    kd: 0.001
    ks: 0.0
    eps: 5.0e-6
    horizon: 10
    weight: 1.0e-11
    model: arx
variants:
  dtsmc: {algorithm: mpdtsmc, predictive: false}
  oidsmc: {algorithm: mpoidsmc, predictive: false}
experiment:
  chapter: 5
  plant: ch4_stage
  # "reference 0-10 um over a 1-s window" (Figs. 5.6-5.7); the frequency is not in the text:
  # 1 Hz assumed (one period in the window).
  trajectory: {kind: book_sine, range_m: 1.0e-5, frequency: 1.0}
  label: "sine 1 Hz, 0-10 um"
  duration: 2.0
  settle: 0.25
  run: [pid, dsmc, iodsmc, mpoidsmc, oidsmc, dsmpc]
  # book Fig. 5.7: OIDSMC PPE 0.3117 / RMS 0.0731 um, MPOIDSMC PPE 0.1586 / RMS 0.0288 um
  book_rmse_m: {oidsmc: 7.31e-8, mpoidsmc: 2.88e-8}
  book_ppe_m: {oidsmc: 3.117e-7, mpoidsmc: 1.586e-7}
