# High-order (fourth-order) piezo-driven micropositioning plant of Xu & Tan (2016), ch. 7.
# The identified model (7.57) and the sampling rate are missing from the book's text, so
# this preset takes the ch. 8 facts for the same NI cRIO / strain-gauge hardware (4th-order
# model, 244 Hz resonance, T = 0.25 ms) and the ch. 7 / ch. 11 gripper numbers.
name: ch7_stage
source: >-
  Xu & Tan (2016), ch. 7 sec. 7.4 (4th-order model, 14.1 % open-loop hysteresis at 1 Hz,
  strain gauge 0.34 um 3-sigma), ch. 8 sec. 8.4 (244 Hz resonance, T = 0.00025 s),
  ch. 11 sec. 11.2 (TS18-H5-202 PSA, 138 um per tip at 0-10 V)
sample_time: 0.00025           # ch. 8: model discretised with T = 0.00025 s (4 kHz)
amplifier:
  gain: 10.0                   # assumed: same PSA (TS18-H5-202) and amplifier as ch. 4
  v_min: -2.0                  # assumed: ch. 4 limits
  v_max: 10.0
dead_zone: null
hysteresis:
  # assumed shape as ch4_stage; alpha tuned to the ch. 7 open-loop h/H = 14.1 % (1 Hz, 0-10 V)
  type: bouc_wen
  alpha: 0.3336
  beta: 0.03
  gamma: 0.01
dynamics:
  # fourth order = two modes (ch. 7 uses n = 4). First mode 244 Hz (ch. 8); second mode
  # 900 Hz and both damping ratios 0.05 assumed (digest ch. 6-8, pitfall 4). DC gains (per
  # actuator volt) scaled so the 0-10 V, 0.5 Hz loop spans 138 um per tip as in ch. 11.
  modes:
    - {dc_gain: 1.5608e-6, natural_frequency: 244.0, damping_ratio: 0.05}
    - {dc_gain: 8.21e-8, natural_frequency: 900.0, damping_ratio: 0.05}
creep: null
delay:
  # assumed: 2 samples (0.5 ms) of D/A-A/D pipeline; Fig. 7.2's phase (down to -600 deg)
  # needs more lag than four poles give.
  time: 0.0005
sensor:
  # book: strain-gauge position sensor, 3-sigma resolution 0.34 um -> std 0.1133 um
  gain: 1.0
  offset: 0.0
  noise_std: 1.133e-7
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact: null
