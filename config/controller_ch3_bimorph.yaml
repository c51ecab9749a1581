# Controller model and gains for the ch. 3 piezo bimorph (Xu & Tan 2016, ch. 3: eq. (3.16)).
# SI units. The model section is ControllerModel.from_plant(load_preset("ch3_bimorph")): the
# 405 Hz, zeta 3.6e-4 mode at T = 4 ms (250 Hz) aliases to 95 Hz, limits 0-100 V (preset).
# Only the choices that differ from the laws' defaults are listed.
model:
  name: ch3_bimorph
  sample_time: 0.004
  continuous:
    num:
    - 12.47
    den:
    - 1.0
    - 1.847
    - 6477000.0
  arx:
    a:
    - 1.4508970551426157
    - 0.9926392241866288
    b:
    - 3.322438364206093e-06
    - 3.307312663403117e-06
  limits:
    u_min: 0.0
    u_max: 100.0
  delay_steps: 0
  source: from_plant(ch3_bimorph)
controllers:
  iodsmc:
    # Delta s = 0 reaching ((7.29) with s_{k+1} = s_k) instead of the deadbeat s_{k+1} = 0: with
    # one sample of latency (free-running plant, DAQ) the deadbeat inverse rings the undamped
    # 95 Hz alias (lock-step 0.018 um, free-running 0.34 um RMSE on a 1 Hz, 4 um sine); with
    # Delta s = 0 0.050 / 0.061 um (bench-graph "freerun", case ch3_sine).
    reaching: delta_s_zero
  mpoidsmc:
    # the ch. 5 law on the exact input-output state (as controller_ch6.yaml)
    model: arx
