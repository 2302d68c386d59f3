# The user study's game (python -m crowd_study.play, make game): the simulator in real time
# with one more person, the player, driven by the page's keys (player/cmd_vel); the estimator;
# the active planner (sync: latest, as on a live robot); the game node (the pages on
# 127.0.0.1, the phases, targets and counters, the session file); the recorder.
# The crowd walks by ORCA with random personalities (the paper's RVO agents). crowd_study.play
# sets run.steps from the phases' durations and, for bots, turns the graph to lock-step.
#
# An overlay of default.yaml (every key is documented there): mappings merge key by key,
# lists and values replace, null removes a key (the node's default applies).
extends: default.yaml

run:
  name: "session-{time}"
  steps: 1480             # crowd_study.play sets it: (trial_s + part1_s + part2_s) / dt_s
  timeout_s: 1200.0       # crowd_study.play sets it from the session's length
  graph_timeout_s: 90.0
  nodes:
    - {name: recorder, module: crowd_bags.recorder_node}
    - {name: sim_node, module: crowd_sim_node.sim_node}
    - {name: estimator_node, module: personality_estimator.estimator_node}
    - {name: planner_node, module: active_planner.planner_node}
    - {name: game_node, module: crowd_study.game_node}
  record:
    - /clock:rosgraph_msgs/msg/Clock
    - robot/odom:nav_msgs/msg/Odometry
    - tracked_agents:crowd_msgs/msg/TrackedAgentArray
    - crowd/ground_truth:crowd_msgs/msg/CrowdGroundTruth
    - cmd_vel:geometry_msgs/msg/Twist
    - planner/diagnostics:crowd_msgs/msg/PlannerDiagnostics
    - personality/beliefs:crowd_msgs/msg/PersonalityBeliefArray
    - personality/crowd_proportions:crowd_msgs/msg/CrowdCategoryProportions
    - personality/grid:crowd_msgs/msg/PersonalityGrid
    - player/cmd_vel:geometry_msgs/msg/TwistStamped
    - player/odom:nav_msgs/msg/Odometry

sim_node:
  ros__parameters:
    clock_mode: realtime
    lockstep_timeout_s: null
    heading_noise_rad: null
    lockstep_wait_for_estimator: false
    motion_model: orca
    player: true
    robot_range_m: 51.0   # the whole room (its diagonal): the game's robot sees everyone, the player included

estimator_node:
  ros__parameters:        # the estimator's defaults
    grid: null
    num_personalities: null
    likelihood: null
    crowd_level: null
    robot_distance_bands: null   # ORCA humans: the population the bands are calibrated on

planner_node:
  ros__parameters:
    robot_distance_bands: null
    mode: active          # crowd_study.play --robot comfort: comfort mode with the player as the user
    sync: latest
    time_budget_s: 0.2

game_node:
  ros__parameters:
    scenario: room        # set from run.scenario
    num_humans: 10        # set from run.humans: the player's track id
