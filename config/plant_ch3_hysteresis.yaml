# Piezoelectric bimorph of Xu & Tan (2016), ch. 3, with a hysteresis that matches the text
# (the identified Bouc-Wen of plant_ch3_bimorph.yaml is nearly linear: about 1 % loop).
name: ch3_hysteresis
source: >-
  Xu & Tan (2016), ch. 3 sec. 3.4: eq. (3.16) from a 0.5 V swept sine, 0-100 V drive,
  ~236-249 um travel (error percentages), hysteresis that a Bouc-Wen model "cannot describe"
  (training max error 6.6 %, test RMSE 2.8 % / 1.9 %); real-time sampling 0.004 s
sample_time: 0.004             # book: real-time control sampling time 0.004 s (250 Hz)
amplifier:
  gain: 1.0                    # book: the model input is the 0-100 V drive voltage itself
  v_min: 0.0                   # book: drive 0-100 V
  v_max: 100.0
dead_zone: null
hysteresis:
  # assumed: asymmetric PI loop with a stiffening one-sided dead-zone superposition, so that
  # the large-signal travel (~245 um at 100 V) exceeds the small-signal (3.16) DC gain
  # x 100 V = 192.5 um, as the text's numbers imply; loop width ~12 % for a 0.5 Hz 0-100 V
  # sine (ch. 1: 10-15 %). Not a Bouc-Wen loop, so the BW fit of (3.3) keeps an error.
  type: modified_pi
  thresholds: [0.0, 6.0, 14.0, 24.0, 36.0, 50.0]
  weights: [0.70, 0.14, 0.10, 0.08, 0.06, 0.04]
  dz_thresholds: [0.0, 55.0, 85.0, 105.0]
  dz_weights: [1.0, 0.45, 0.45, 0.35]
dynamics:
  # book eq. (3.16): G(s) = 1.247e7 / (s^2 + 1.847 s + 6.477e6) um/V, DC 1.925 um/V, 405 Hz,
  # with the damping raised from the fit's zeta = 3.6e-4 to an assumed 0.05: with the
  # printed value no PID gains at 250 Hz stabilise the aliased mode with any useful gain at
  # 2 Hz (closed-loop poles checked on a grid), while the book's Ziegler-Nichols PID works;
  # the text itself says the second-order fit misses the phase above 100 Hz.
  num: [12.47]
  den: [1.0, 254.5, 6.477e6]
creep: null                    # book: not modelled in ch. 3
delay: null
sensor:
  # laser displacement sensor; ch. 3 gives no noise figure. Assumed: std 10 nm
  gain: 1.0
  offset: 0.0
  noise_std: 1.0e-8
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact: null
