# PSA-driven XY nanopositioning stage of Xu & Tan (2016), ch. 2 (x axis; cross-talk 1.17 %
# is below the decoupling the book assumes, so one axis is simulated).
# Units: SI (m, V, N, s). Chain: command -> amplifier -> hysteresis -> dynamics + creep -> sensor.
name: ch2_stage
source: >-
  Xu & Tan (2016), ch. 2 sec. 2.2: 0-8 V into the HV amplifier, x travel about 87-90 um
  (Table 2.4 and the error percentages), loops that widen with amplitude and with input
  frequency over 1-10 Hz (Figs. 2.2-2.3); test bed (Fig. 2.1) and Tables 2.1-2.3 missing
sample_time: 0.0005            # assumed: 2 kHz loop (the book's control rate is not in the text)
amplifier:
  gain: 12.5                   # assumed: 0-8 V command -> 0-100 V at the PSA (gain not stated)
  v_min: 0.0                   # book: 0-8 V amplifier input
  v_max: 8.0
dead_zone: null
hysteresis:
  # assumed: an asymmetric Prandtl-Ishlinskii loop with a one-sided dead-zone superposition,
  # thresholds unevenly spaced (not the identification grid (2.38)); weights tuned to a
  # 12.9 % loop for a 1 Hz 0-8 V sine (ch. 1: 10-15 % of travel), 17 % at 10 Hz.
  type: modified_pi
  thresholds: [0.0, 4.0, 9.0, 15.5, 23.0, 32.0, 43.0, 56.0]
  weights: [0.62, 0.14, 0.10, 0.08, 0.06, 0.04, 0.03, 0.02]
  dz_thresholds: [0.0, 35.0, 70.0]
  dz_weights: [1.0, 0.12, 0.10]
dynamics:
  # assumed: first mode 420 Hz, zeta 0.08; DC 0.80 um per actuator volt (with the loop and
  # the creep terms: ~90 um travel for a 0-8 V 1 Hz sine)
  modes:
  - {dc_gain: 8.0e-7, natural_frequency: 420.0, damping_ratio: 0.08}
creep:
  # assumed rate dependence: a viscoelastic term (tau 25 ms) makes the loop widen from 1 to
  # 10 Hz as in Fig. 2.3, and a slow creep term (tau 2 s)
  gains: [8.0e-8, 4.0e-8]
  time_constants: [0.025, 2.0]
delay: null
sensor:
  # capacitive sensor assumed (the book's sensor is in the missing Fig. 2.1): std 5 nm
  gain: 1.0
  offset: 0.0
  noise_std: 5.0e-9
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact: null
