# XY nanopositioning stage: two piezo-stack axes, each the ch. 4 stage's chain (amplifier ->
# Bouc-Wen hysteresis -> second-order dynamics -> capacitive sensor), one sample time.
# Units: SI (m, V, N, s). Read by physics.joints.stage_from_name (the nodes' `plant: xy_stage`);
# each joint is a one-joint plant description: `base` (a preset) and the keys that differ.
name: xy_stage
source: >-
  Assumed: two axes of the Xu & Tan (2016) ch. 4 stage (TS18-H5-202, eq. (4.76)); the y axis is
  assumed stiffer and lighter-loaded (higher first mode, lower gain), as the outer axis of a
  stacked XY stage typically is not; no cross-coupling modelled
joints:
  x:
    base: ch4_stage            # eq. (4.76) as it is: 5.46 um/V, first mode 522 Hz, zeta 0.028
  y:
    base: ch4_stage
    dynamics:
      # assumed: G(s) = 41.6 / (s^2 + 240 s + 1.6e7) m per command volt (x 10 gain), i.e.
      # DC 2.6 um/V per command volt, first mode 637 Hz, zeta 0.030
      num: [4.16]
      den: [1.0, 240.0, 1.6e7]
    hysteresis:
      type: bouc_wen
      alpha: 0.30              # assumed (x: 0.3403): a slightly narrower loop
      beta: 0.03
      gamma: 0.01
