# Piezo-bimorph microgripper arm of Xu & Tan (2016), ch. 10 (ADSMGIC), grasping a microgear.
# Units: SI (m, V, N, s). Chain: command -> amplifier -> hysteresis -> dynamics (+ contact).
name: ch10_gripper
source: >-
  Xu & Tan (2016), ch. 10 sec. 10.4: eq. (10.43) G_p = 1.1292e8 / (s^2 + 126.8 s + 5.943e6)
  um/V, bimorph stiffness 2.17e3 N/m, environment stiffness ~2e3 N/m, the gear touching the
  arm from the start, T = 0.02 s
sample_time: 0.02              # book: T = 0.02 s (controller hardware limit)
amplifier:
  gain: 1.0                    # book: (10.43) is from the amplifier input voltage
  v_min: -2.0                  # assumed command range
  v_max: 5.0
dead_zone: null
hysteresis:
  # assumed Bouc-Wen (n = 1): the book lumps hysteresis into P (10.1); loop ~8 % for a
  # 0-1-0 V swing over 10 s (Fig. 10.4 shows a visible loop).  The observer (10.42) with x1
  # from the linear G_p then errs by 1.5 mN RMS, 2.2 mN max without force (Fig. 10.4d:
  # about +-1 mN, which alpha 0.05 would give)
  type: bouc_wen
  alpha: 0.15
  beta: 2.5
  gamma: 0.8
dynamics:
  # book eq. (10.43): 1.1292e8 um/V/s^2 = 112.92 m/V/s^2; DC 19.0 um/V, 388 Hz, zeta 0.026
  num: [112.92]
  den: [1.0, 126.8, 5.943e6]
creep: null
delay: null
sensor:
  # position sensor noise assumed: std 50 nm
  gain: 1.0
  offset: 0.0
  noise_std: 5.0e-8
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact:
  object_position: 0.0         # book: the microgear touches the arm from the start (x_e = 0)
  stiffness: 2000.0            # book: K_e ~ 2e3 N/m
  tip_stiffness: 2170.0        # book: bimorph stiffness 2.17e3 N/m (s_p = 1/2170 m/N)
  damping: 0.0
