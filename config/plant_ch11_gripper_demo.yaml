# Demo override of plant_ch11_gripper.yaml for `make demo` (owned by the grasp part; see docs/grasp.md).
# Identical to the preset except the tip dynamics. The preset's assumed 244 Hz mode (zeta 0.3)
# has a ZOH zero at -0.86 that the one-step model inversion of the incremental DSMC (11.9) turns
# into a two-sample command chatter (about 0.26 V per sample with the book's sensor noise); the
# tips then bounce on the wire (in contact the mode moves to ~810 Hz, near the 1 kHz Nyquist rate)
# and the force overshoots f_grip several times over. The book's identified model is missing
# (Fig. 11.5, [X]); this file uses the first-order tip of the digest's sanity check (ch. 9-11
# digest sec. 3.12: tau = 2 ms, plus a fast 0.1 ms pole), with which the unchanged Table 11.2 gains reproduce Table 11.3
# magnitudes. Same DC gain (138 um per tip at 10 V with the hysteresis), contact, sensors, creep.
name: ch11_gripper_demo
source: >-
  Xu & Tan (2016), ch. 11 secs. 11.2-11.4 and Table 11.2: TS18-H5-202 PSA, 276 um gripping
  range (138 um per tip) at 0-10 V / 0.5 Hz, strain-gauge position and force sensors
  (3-sigma 0.345 um and 1.501 mN, means -0.016 um and 0.002 mN), 2 kHz cRIO loop, 300 um wire
sample_time: 0.0005            # book: sampling rate 2 kHz (Table 11.2)
amplifier:
  gain: 10.0                   # assumed: same PSA and amplifier as ch. 4 (not stated in ch. 11)
  v_min: -2.0                  # assumed: ch. 4 limits; the book drives 0-10 V
  v_max: 10.0
dead_zone: null
hysteresis:
  # assumed Bouc-Wen, shape as ch4_stage; alpha tuned to h/H = 14.1 % at 0.5 Hz, 0-10 V
  # (ch. 7 reports 14.1 % open loop for what is very probably this gripper; ch. 11 shows
  # "a significant hysteresis effect" without a number).
  type: bouc_wen
  alpha: 0.3318
  beta: 0.03
  gamma: 0.01
dynamics:
  # assumed tip lag tau1 = 2 ms (digest ch. 9-11 sec. 3.12) plus a fast pole tau2 = 0.1 ms (the
  # contact model needs relative degree 2); DC gain as the preset (1.6413e-6 m per actuator volt):
  # G(s) = dc / ((tau1 s + 1)(tau2 s + 1)) = 8.2065 / (s^2 + 10500 s + 5e6)
  num: [8.2065]
  den: [1.0, 10500.0, 5.0e6]
creep:
  # book: "a slight drift ... caused by the PSA with a constant voltage input" (Fig. 11.3a),
  # size not given. Assumed: two slow terms adding 1 % + 1 % of the DC gain after a step
  # (time constants 1 s and 10 s, i.e. about 1.5 um after 10 s at 5 V).
  gains: [1.6413e-8, 1.6413e-8]
  time_constants: [1.0, 10.0]
delay: null
sensor:
  # book: position strain gauges, mean -0.016 um, 3-sigma 0.345 um -> std 0.115 um.
  gain: 1.0
  offset: -1.6e-8
  noise_std: 1.15e-7
  drift_rate: 0.0              # the book attributes the drift to the PSA: see creep
  quantisation: 0.0            # NI-9237 24-bit A/D: negligible
force_sensor:
  # book: quarter-bridge strain gauge, mean 0.002 mN, 3-sigma 1.501 mN -> std 0.5003 mN
  gain: 1.0
  offset: 2.0e-6
  noise_std: 5.003e-4
  drift_rate: 0.0              # book: none reported for the force channel
  quantisation: 0.0
contact:
  # 300 um copper wire (book). Initial gap missing: assumed 420 um, so each tip touches the
  # wire after (420 - 300) / 2 = 60 um of travel (Figs. 11.8/11.10 show contact below 100 um).
  object_position: 6.0e-5
  # the wire is effectively rigid; stiffness set by the force flexure: assumed 10 mN/um
  # (a 2-20 mN/um range reproduces Table 11.3 magnitudes, digest ch. 9-11 sec. 3.12)
  stiffness: 1.0e4
  # assumed tip compliance 1 um/mN (same source), so 20 mN (f_grip) needs about 1.6 V
  tip_stiffness: 1.0e3
  # assumed: about 10 % of critical damping of the in-contact mode
  damping: 0.4
