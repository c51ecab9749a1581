# PSA-driven micropositioning stage with a bridge-type amplifier, Xu & Tan (2016), ch. 9.
# Units: SI (m, V, N, s). Chain: command -> amplifier -> hysteresis -> dynamics -> sensor.
name: ch9_stage
source: >-
  Xu & Tan (2016), ch. 9 sec. 9.4: 5 kHz loop (T = 0.0002 s), resonance 470 Hz (second-order
  fit valid to 600 Hz), open loop 10 V 0.2 Hz sine: H = 94.9 um, h = 16.5 um (17.4 %),
  laser displacement sensor; Table 9.1 (alpha1, alpha0, beta0) missing
sample_time: 0.0002            # book: T = 0.0002 s for PID and MRACPE
amplifier:
  gain: 10.0                   # assumed: 0-10 V command -> 0-100 V at the PSA
  v_min: 0.0                   # book: Fig. 9.4 input 0-10 V
  v_max: 10.0
dead_zone: null
hysteresis:
  # Bouc-Wen (n = 1) per actuator volt; the book lumps hysteresis into f(t) (9.2). Assumed
  # shape beta, gamma; alpha tuned to h/H = 17.4 % for the 0.2 Hz 0-10 V sine (Fig. 9.4).
  type: bouc_wen
  alpha: 0.398
  beta: 0.03
  gamma: 0.01
dynamics:
  # book: resonance 470 Hz; damping assumed (zeta 0.03); DC 1.18 um per actuator volt
  # gives ~95 um travel at 10 V with the hysteresis above.
  modes:
  - {dc_gain: 1.18e-6, natural_frequency: 470.0, damping_ratio: 0.03}
creep: null
delay: null
sensor:
  # laser displacement sensor (index p. 195; the later chapters' Keyence resolves 25 nm):
  # assumed std 10 nm, no quantisation
  gain: 1.0
  offset: 0.0
  noise_std: 1.0e-8
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact: null
