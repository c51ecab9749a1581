# PSA-driven XY nanopositioning stage of Xu & Tan (2016), ch. 2, with a family-neutral
# (Preisach) hysteresis: ch2_stage with the hysteresis block replaced (x axis; cross-talk 1.17 %
# is below the decoupling the book assumes, so one axis is simulated).
# Units: SI (m, V, N, s). Chain: command -> amplifier -> hysteresis -> dynamics + creep -> sensor.
name: ch2_stage_preisach
source: >-
  Xu & Tan (2016), ch. 2 sec. 2.2: 0-8 V into the HV amplifier, x travel about 87-90 um
  (Table 2.4 and the error percentages), loops that widen with amplitude and with input
  frequency over 1-10 Hz (Figs. 2.2-2.3); test bed (Fig. 2.1) and Tables 2.1-2.3 missing
sample_time: 0.0005            # assumed: 2 kHz loop (the book's control rate is not in the text)
amplifier:
  gain: 12.5                   # assumed: 0-8 V command -> 0-100 V at the PSA (gain not stated)
  v_min: 0.0                   # book: 0-8 V amplifier input
  v_max: 8.0
dead_zone: null
hysteresis:
  # assumed, and from outside the three model families the ch. 2 bench compares (Bouc-Wen
  # n = 1, modified PI, LSSVM), so that no candidate is fitted to a plant of its own form: a
  # discretised Preisach operator (relays on 0-100 V, 50 x 50 cells) with a bivariate
  # Gaussian density in the coercive c = (alpha - beta)/2 and interaction m = (alpha + beta)/2
  # coordinates, plus a reversible (diagonal) part.  Fixed from these targets only, before
  # any ch. 2 controller ran on this preset, and not changed after (the rest of the chain is
  # ch2_stage's):
  #   loop width 12.9 % of travel for a 1 Hz 0-8 V sine (ch2_stage's; ch. 1: 10-15 %)
  #     -> 12.9 %; at 10 Hz wider (Fig. 2.3, through the creep block) -> 17.4 %
  #   travel about 90 um for 0-8 V (Table 2.4 percentages: 87-90 um) -> 89.8 um
  #   the loop widens with amplitude (Fig. 2.2c): 0-2 / 0-4 / 0-6 / 0-8 V at 1 Hz
  #     -> 3.2 / 6.7 / 11.2 / 12.9 %
  #   asymmetric, widest in the upper half of the input (what the book's modified PI adds
  #     to the symmetric PI): branch gap at 6 V / at 2 V -> 1.45
  # Choices: density centre m0 = 60 V (above mid-range: the asymmetry), a broad coercive
  # spread (c up to ~45 V: loops keep widening up to full amplitude), mass and reversible
  # slope scaled to the width and the travel.
  type: preisach
  v_min: 0.0
  v_max: 100.0
  cells: 50
  mass: 22.2                   # [V] hysteretic output with every relay up
  coercive: [10.0, 15.0]       # [V] centre c0 and spread of the Gaussian along c
  interaction: [60.0, 25.0]    # [V] centre m0 and spread along m
  reversible: [0.798, 0.798]   # diagonal density at 0 V and 100 V (linear between) [V/V]
dynamics:
  # assumed: first mode 420 Hz, zeta 0.08; DC 0.80 um per actuator volt (with the loop and
  # the creep terms: ~90 um travel for a 0-8 V 1 Hz sine)
  modes:
  - {dc_gain: 8.0e-7, natural_frequency: 420.0, damping_ratio: 0.08}
creep:
  # assumed rate dependence: a viscoelastic term (tau 25 ms) makes the loop widen from 1 to
  # 10 Hz as in Fig. 2.3, and a slow creep term (tau 2 s)
  gains: [8.0e-8, 4.0e-8]
  time_constants: [0.025, 2.0]
delay: null
sensor:
  # capacitive sensor assumed (the book's sensor is in the missing Fig. 2.1): std 5 nm
  gain: 1.0
  offset: 0.0
  noise_std: 5.0e-9
  drift_rate: 0.0
  quantisation: 0.0
force_sensor: null
contact: null
