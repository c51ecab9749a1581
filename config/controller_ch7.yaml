# Controller model and gains for the ch. 7 high-order stage (Xu & Tan 2016, ch. 7: IODSMC).
# SI units. The ch. 7 sampling rate is not in the book; 2 kHz is used (ch. 11, the same
# gripper hardware, runs at 2 kHz). At the preset's 4 kHz the one-step inversion amplifies the
# 0.113 um sensor noise into saturation (docs/control.md). The model section is
# ControllerModel.from_plant(replace(load_preset("ch7_stage"), sample_time=5e-4)): the 4th-order
# model, its exact ZOH ARX (n = m = 4) and the 0.5 ms pipeline delay = 1 extra sample.
model:
  name: ch7_stage
  sample_time: 0.0005
  continuous:
    num:
    - 62.938383887328854
    - 24769.712368713168
    - 1234796172.4223514
    den:
    - 1.0
    - 718.7963991413446
    - 34414599.93508171
    - 6231576994.151163
    - 75159545463652.78
  arx:
    a:
    - 0.26171603532437127
    - -0.6090541843320829
    - 0.48178159765884737
    - 0.6980963143454834
    b:
    - 5.744022945286531e-06
    - 1.0412920961488936e-05
    - 9.613186800427886e-06
    - 4.336665054949229e-06
  limits:
    u_min: -2.0
    u_max: 10.0
  delay_steps: 1
  source: ControllerModel.from_plant(load_preset('ch7_stage'), sample_time=0.0005)
controllers:
  pid:
    # Book baseline (7.58), tuned as the book says ("quicker response without overshoot"),
    # picked from a grid as the one whose 40 um step settles (5 %) in 65 ms, the book's PID
    # figure (0.0638 s): K_I K_dc = 0.04, K_P K_dc = 0.6, K_D K_dc = 0.05 (K_dc = 16.43 um/V).
    kp: 36520.8
    ki: 2434.7
    kd: 3043.4
  dsmc:
    # ch. 11 Table 11.2 gains: lambda_P = 4000, lambda_I = 1, lambda_S = 0.4 um, eps = 7000
    # (um units of s) -> ks = 4e-7 m, eps = 7e-3 m; s(k) = 0 reaching (11.4); full ARX model.
    lambda_p: 4000.0
    lambda_i: 1.0
    ks: 4.0e-7
    eps: 7.0e-3
    reaching: s_next_zero
    model: arx
  iodsmc:
    # ch. 7: PID-type surface with the ch. 8 gains' ratios; eps = 1 um (book), small Ks.
    kp: 0.001
    ki: 0.0055
    kd: 0.001
    ks: 1.0e-8
    eps: 1.0e-6
    reaching: s_next_zero
    model: arx
  mpoidsmc:
    # ch. 5 law on the exact input-output state of the 4th-order ARX (the second-order
    # observer cannot represent this plant); G = 1, K_I = 0.1111, N = 10, w tuned in SI.
    g: 1.0
    k_i: 0.1111111111111111
    predictive: true
    horizon: 10
    weight: 5.0e-10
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
variants:
  oidsmc: {algorithm: mpoidsmc, predictive: false}
experiment:
  chapter: 7
  plant: ch7_stage
  sample_time: 0.0005          # overrides the preset's 0.25 ms (see the header)
  trajectory: {kind: book_sine, range_m: 4.0e-5, frequency: 5.0}
  label: "sine 5 Hz, 0-40 um"
  duration: 1.0
  settle: 0.2
  run: [pid, dsmc, iodsmc, mpoidsmc, oidsmc, dsmpc]
  # book Table 7.2 (5 Hz): PID PPE 17.773 / RMSE 5.882 um, IODSMC PPE 3.782 / RMSE 0.802 um
  book_rmse_m: {pid: 5.882e-6, iodsmc: 8.02e-7}
  book_ppe_m: {pid: 1.7773e-5, iodsmc: 3.782e-6}
