# Controller model and gains for the ch. 9 stage (Xu & Tan 2016, ch. 9: MRACPE).
# SI units. model = ControllerModel.from_plant(load_preset('ch9_stage')) at 5 kHz.
# pid: (9.33) K_p = 0.01, K_i = 0.0023, K_d = 0.029 V/um (positional = incremental form).
# mracpe: reference model 150 Hz, zeta 0.7; dead zone 0.2 um, leakage 10/s; docs/control.md.
model:
  name: ch9_stage
  sample_time: 0.0002
  continuous:
    num:
    - 102.90523289587016
    den:
    - 1.0
    - 177.1858256624643
    - 8720782.448802557
  arx:
    a:
    - -1.6323078855690443
    - 0.9651833794944326
    b:
    - 1.975701300560573e-06
    - 1.952229527812932e-06
  limits:
    u_min: 0.0
    u_max: 10.0
  delay_steps: 0
  source: from_plant(ch9_stage)
controllers:
  pid:
    kp: 10000.0
    ki: 2300.0
    kd: 29000.0
  mracpe:
    ref_frequency: 150.0
    ref_damping: 0.7
    eps: 2.0e-07
    adapt_rate: 10.0
    gain_band: 0.5
    q_ratio: 1.0
    leakage: 10.0
