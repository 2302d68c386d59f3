# The plain graph: ORCA humans, the estimator and the go-to-waypoint patrol controller.
# python -m crowd_tools.orchestrate --config config/patrol.yaml
#
# An overlay of default.yaml (every key is documented there): mappings merge key by key,
# lists and values replace, null removes a key.
extends: default.yaml

run:
  nodes:
    - {name: recorder, module: crowd_bags.recorder_node}
    - {name: sim_node, module: crowd_sim_node.sim_node}
    - {name: estimator_node, module: personality_estimator.estimator_node}
    - {name: patrol_node, module: active_planner.patrol_node}

sim_node:
  ros__parameters:        # the simulator's defaults: ORCA humans
    motion_model: null
    heading_noise_rad: null

estimator_node:
  ros__parameters:        # ORCA humans: the population the robot-distance bands are calibrated on
    robot_distance_bands: null

planner_node: null

patrol_node:
  ros__parameters:
    scenario: room        # set from run.scenario
