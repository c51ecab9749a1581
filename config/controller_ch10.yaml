# Controller model and gains for the ch. 10 gripper arm (Xu & Tan 2016, ch. 10: ADSMGIC).
# SI units. model = ControllerModel.from_plant(load_preset('ch10_gripper')) at 50 Hz.
# adsmgic: target impedance M = 1, zeta = 1, wn = 1000 pi, K_f = K/5 (um/mN) = 2e-4 K
# (m/N), K_5 = 0.43 (Table 10.2 case II); delta in m/s^2 (the units of s): the book's
# 1e5 um/s^2 (Figs. 10.6f/10.7f); the adaptive gain (10.33) from zero ("can be set as zero
# initially") at gamma [N per sample] = bound (10.31) T / 3 s, the bound 3.38e-4 N being
# the largest |P~| of the estimator alone on ch10_gripper (Table 10.2 case I, docs/control.md).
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
    ks: 0.0
    delta: 0.1
    adaptive: true
    gamma: 2.254e-06
    kf_ratio: 0.0002
    imp_frequency: 500.0
    imp_damping: 1.0
    stiffness: 2170.0
