# Piezoelectric bimorph actuator of Xu & Tan (2016), ch. 3 (laser displacement sensor).
name: ch3_bimorph
source: >-
  Xu & Tan (2016), ch. 3 sec. 3.4: eq. (3.16) from a 0.5 V swept sine, Bouc-Wen values
  D = 2.4373e-6 m/V, alpha = 0.1947, beta = 3.3626, gamma = -2.8526 (PSO, 0-100 V drive)
sample_time: 0.004             # book: real-time control sampling time 0.004 s (250 Hz)
amplifier:
  gain: 1.0                    # book: the model input is the 0-100 V drive voltage itself
  v_min: 0.0                   # book: drive 0-100 V
  v_max: 100.0
dead_zone: null
hysteresis:
  # book Bouc-Wen (3.1)-(3.2), n = 1: alpha, beta, gamma as identified (h = H / D in volts).
  # Note (digest sec. 3.4): these give a narrow loop (about 1.4 % at 0.5 Hz, 0-100 V); the
  # book itself says BW "cannot describe the complicated hysteresis" of this bimorph.
  type: bouc_wen
  alpha: 0.1947
  beta: 3.3626
  gamma: -2.8526
dynamics:
  # book eq. (3.16): G(s) = 1.247e7 / (s^2 + 1.847 s + 6.477e6) um/V = 12.47 / (...) m/V;
  # DC 1.925 um/V, first mode 405 Hz, zeta 3.6e-4 (exact ZOH: the mode aliases at 250 Hz).
  num: [12.47]
  den: [1.0, 1.847, 6.477e6]
creep: null                    # book: not modelled in ch. 3
delay: null                    # book: phase mismatch above 100 Hz not modelled
sensor:
  # laser displacement sensor; ch. 3 gives no noise figure. Assumed: std 10 nm (the
  # Keyence LK-H055 of later chapters resolves 25 nm), no quantisation.
  gain: 1.0
  offset: 0.0
  noise_std: 1.0e-8
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact: null
