# Piezo-stack nanopositioning stage of Xu & Tan (2016), ch. 4 and 5.
# Units: SI (m, V, N, s). Chain: command -> amplifier -> hysteresis -> dynamics -> sensor.
name: ch4_stage
source: >-
  Xu & Tan (2016), Advanced Control of Piezoelectric Micro-/Nano-Positioning Systems,
  ch. 4 sec. 4.5 (= ch. 5): TS18-H5-202 PSA stage, eq. (4.76) = (5.50), Fig. 4.2, 2 kHz dSPACE loop
sample_time: 0.0005            # book: closed-loop sampling 2 kHz (T = 0.5 ms), ch. 4 and 5
amplifier:
  gain: 10.0                   # book: voltage amplifier gain 10
  v_min: -2.0                  # book: control signal limited to -2 ... 10 V at the D/A
  v_max: 10.0                  #   (-20 ... 100 V at the PSA)
dead_zone: null                # book: none reported
hysteresis:
  # Bouc-Wen (2.1)-(2.2), n = 1, per actuator volt. The book leaves f_h unmodelled, so these
  # are assumed: beta, gamma set the loop shape (beta * 100 V = 3), alpha tuned so that the
  # open-loop 0.5 Hz, 0-10 V sine gives h/H = 14.4 % (book Fig. 4.2: 11.3 um of 78.4 um).
  type: bouc_wen
  alpha: 0.3403                # tuned: h/H = 14.4 % (test_physics_presets.py checks +- 1 %)
  beta: 0.03                   # assumed [1/V]
  gamma: 0.01                  # assumed [1/V]
dynamics:
  # book eq. (4.76): G(s) = 5.876e7 / (s^2 + 183.7 s + 1.076e7) um per D/A volt
  #   = 58.76 / (...) m per command volt; the dynamics here take actuator volts (x 10 gain),
  #   so num = 58.76 / 10. DC 5.461e-6 m/V per command volt, first mode 522 Hz, zeta 0.028.
  num: [5.876]
  den: [1.0, 183.7, 1.076e7]
creep: null                    # book: not modelled (lumped into the disturbance)
delay: null                    # book: none reported
sensor:
  # capacitive sensor; the book gives no noise figure. Assumed: std 3 nm (3 sigma ~ 10 nm,
  # in line with the "better than 10 nm" resolution of Fig. 4.7) and a 16-bit DS1103 A/D
  # over a 100 um range (100e-6 / 65536 = 1.526e-9 m).
  gain: 1.0
  offset: 0.0
  noise_std: 3.0e-9
  drift_rate: 0.0
  quantisation: 1.526e-9
force_sensor: null
contact: null
