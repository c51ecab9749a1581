# The XY stage graph: plant (time master, lock-step, one Plant per joint) <- controller (one DSMC
# core per joint) <- reference (a sine per joint), in namespace /stage.
# `piezo-ros launch bringup_xy_stage.yaml` starts it; joints x and y (config/plant_xy_stage.yaml).
description: XY nanopositioning stage under DSMC per joint, x 1 Hz 8 um and y 2 Hz 4 um sines
namespace: stage
parameters:                     # given to every node (after its params file)
  plant: xy_stage
nodes:
  - executable: plant_node
    params_file: plant_params.yaml
    # sample 0 once all are up and connected, and the controller and the reference node say
    # their endpoints matched (~/ready): the first /clock starts the set-points.
    # lockstep_timeout: a lock-step graph waits for every command (a timeout would hold a
    # command at a wall-clock moment, different on every run); 10 s still reports a lost node
    parameters: {lockstep_timeout: 10.0,
                 wait_for_nodes: [controller_node, reference_node], wait_for_topics: [reference],
                 wait_for_publishers: [controller_node/ready, reference_node/ready]}
    required: true
  - executable: controller_node
    params_file: controller_xy_stage_params.yaml
    # each sample waits for the set-point of the next (the reference node's, sent on /clock):
    # the same commands on every run, whatever the arrival order
    parameters: {sync_inputs: true}
  - executable: reference_node
    params_file: reference_params.yaml
    # one set-point per joint and sample; 0.5 s of simulated time ahead, as bringup_stage.yaml
    parameters:
      lead_time: 0.5
      joints: [x, y]
      joint_params: ["{amplitude: 8.0e-6, frequency: 1.0, offset: 1.0e-5}",
                     "{amplitude: 4.0e-6, frequency: 2.0, offset: 6.0e-6}"]
