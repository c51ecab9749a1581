# The stage graph: plant (time master, lock-step) <- controller <- reference, in namespace /stage.
# Read by `piezo-ros launch bringup_stage.yaml` and by launch/stage.launch.py.
description: ch. 4 nanopositioning stage under PID, 2 Hz 10 um sine
namespace: stage
parameters:                     # given to every node (after its params file)
  plant: ch4_stage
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
    params_file: controller_params.yaml
    # each sample waits for the set-point of the next (the reference node's, sent on /clock):
    # the same commands on every run, whatever the arrival order
    parameters: {sync_inputs: true}
  - executable: reference_node
    params_file: reference_params.yaml
    # lock-step runs faster or slower than real time: 0.5 s of simulated time (1000 samples) ahead
    # keeps the set-points in the controller's buffer (20000) even when this process is starved
    # for a while on a loaded machine (0.1 s was not always enough here)
    parameters: {lead_time: 0.5}
