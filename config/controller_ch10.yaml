# Controller model and gains for the ch. 10 gripper arm (Xu & Tan 2016, ch. 10: ADSMGIC).
# SI units. model = ControllerModel.from_plant(load_preset('ch10_gripper')) at 50 Hz.
# adsmgic: target impedance M = 1, zeta = 1, wn = 1000 pi, K_f = K/5 (um/mN) = 2e-4 K
# (m/N), K_5 = 0.43 (Table 10.2 case II); K_S and gamma in N, delta in m/s^2 (the units of s:
# the book's per-step contraction 0.065 carried to SI, docs/control.md).
model:
  name: ch10_gripper
  sample_time: 0.02
  continuous:
    num:
    - 112.92
    den:
    - 1.0
    - 126.8
    - 5943000.0
  arx:
    a:
    - -0.025519753267361354
    - 0.07918249716311845
    b:
    - 1.8897013110551197e-05
    - 1.1231109077192158e-06
  limits:
    u_min: -2.0
    u_max: 5.0
  delay_steps: 0
  source: from_plant(ch10_gripper)
controllers:
  adsmgic:
    k5: 0.43
    ks: 0.0002
    delta: 14.4
    adaptive: true
    gamma: 1.26e-07
    kf_ratio: 0.0002
    imp_frequency: 500.0
    imp_damping: 1.0
    stiffness: 2170.0
