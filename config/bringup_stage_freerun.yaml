# The stage graph as hardware runs it: plant free-running at 2 kHz on the wall clock, each command
# applied one sample after the measurement it answers (latency_steps: 1, as a DAQ that writes at
# the next tick), the controller designed for that latency, a divergence guard on.
# `piezo-ros launch bringup_stage_freerun.yaml` starts it, in namespace /stage.
description: ch. 4 nanopositioning stage free-running at 2 kHz under DSMC, 1 Hz 8 um sine
namespace: stage
parameters:                     # given to every node (after its params file)
  plant: ch4_stage
nodes:
  - executable: plant_node
    params_file: plant_params.yaml
    parameters: {mode: free_running, latency_steps: 1}
    required: true
  - executable: controller_node
    params_file: controller_params.yaml
    # designed for the plant's latency; the guard holds 0 V after 400 samples (0.2 s) with the
    # command on a limit half of the time, or the position outside the travel
    parameters: {algorithm: dsmc, latency_steps: 1, guard_periods: 400}
  - executable: reference_node
    params_file: reference_params.yaml
    parameters: {params: "{amplitude: 8.0e-6, frequency: 1.0, offset: 8.0e-6}"}
