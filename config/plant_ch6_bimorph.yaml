# Four-layer piezoelectric bimorph (brass-reinforced) of Xu & Tan (2016), ch. 6 (DSMC).
name: ch6_bimorph
source: >-
  Xu & Tan (2016), ch. 6 sec. 6.4: eq. (6.30) from a 0.5 V, 1-1000 Hz sine test,
  T = 0.004 s, Table 6.2 (DSMC #2 RMSE 0.049 um "almost the noise level of the sensor")
sample_time: 0.004             # book: T = 0.004 s (250 Hz), chosen below tau/3 = 0.0053 s
amplifier:
  gain: 1.0                    # assumed: (6.30) is from the control voltage; no amplifier given
  v_min: -10.0                 # assumed: +-10 V D/A range (book: not stated)
  v_max: 10.0
dead_zone: null
hysteresis:
  # assumed Bouc-Wen (n = 1): the book lumps hysteresis into P (6.1). beta, gamma give the
  # loop shape over a 0-2 V range; alpha tuned to h/H = 12 % for a 1 Hz, 0-2 V sine
  # (within the 10-15 % of travel of ch. 1).
  type: bouc_wen
  alpha: 0.2613
  beta: 1.5
  gamma: 0.5
dynamics:
  # book eq. (6.30): G(s) = 1.141e8 / (s^2 + 126.8 s + 5.943e6) um/V = 114.1 / (...) m/V;
  # DC 19.20 um/V, 388 Hz, zeta 0.026.
  num: [114.1]
  den: [1.0, 126.8, 5.943e6]
creep: null
delay: null
sensor:
  # derived: the book calls the 0.049 um RMSE of DSMC #2 almost the sensor noise level,
  # so std 0.045 um (assumed slightly below it); no quantisation given.
  gain: 1.0
  offset: 0.0
  noise_std: 4.5e-8
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact: null
