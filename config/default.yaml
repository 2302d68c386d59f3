# One run of the whole loop: `python -m crowd_tools.orchestrate` runs it once;
# `make run` (python -m crowd_tools.main_job) runs it in active and inactive mode on one seed.
# config/patrol.yaml is the same graph with ORCA humans and the plain patrol controller.
#
# run:            how the run is started; the command line overrides it (--steps, --seed,
#                 --name, --scenario, --humans, --set run.KEY=VALUE).
# <node>:         one section per node of run.nodes, in ROS parameters-file form
#   ros__parameters:   (--set NODE.PARAM=VALUE overrides one; values are read as YAML)
#
# run.scenario, run.humans (as num_humans) and run.seed are written into the sim's
# parameters and into every other node section that lists that parameter (the value
# listed there is replaced). The sim also gets max_steps = run.steps and autostart = false
# (the run starts it through sim/start); the recorder gets bag_path and topics = run.record.
run:
  name: "{scenario}-n{humans}-seed{seed}-{time}"   # directory under --out-dir (./bags)
  steps: 300              # simulation steps; the sim publishes steps 0..steps, then exits
  seed: 0
  scenario: room          # room, ring or ring3x
  humans: 10
  sim: sim_node           # the node that is started via sim/start and ends the run
  recorder: recorder      # the node that writes the bag
  timeout_s: 600.0        # wall-clock limit of the stepping (s)
  graph_timeout_s: 60.0   # wall-clock limit for the graph to connect (s)
  stop_grace_s: 5.0       # SIGINT, then SIGTERM, then SIGKILL, this far apart (s)
  nodes:                  # started in this order, each `python -m MODULE`
    - {name: recorder, module: crowd_bags.recorder_node}
    - {name: sim_node, module: crowd_sim_node.sim_node}
    - {name: estimator_node, module: personality_estimator.estimator_node}
    - {name: planner_node, module: active_planner.planner_node}
  record:                 # topic:type; the run starts once each has a publisher
    - /clock:rosgraph_msgs/msg/Clock
    - robot/odom:nav_msgs/msg/Odometry
    - robot/scan:sensor_msgs/msg/LaserScan
    - tracked_agents:crowd_msgs/msg/TrackedAgentArray
    - crowd/ground_truth:crowd_msgs/msg/CrowdGroundTruth
    - visualization/crowd:visualization_msgs/msg/MarkerArray
    - cmd_vel:geometry_msgs/msg/Twist
    - planner/diagnostics:crowd_msgs/msg/PlannerDiagnostics
    - personality/beliefs:crowd_msgs/msg/PersonalityBeliefArray
    - personality/crowd_proportions:crowd_msgs/msg/CrowdCategoryProportions
    - personality/grid:crowd_msgs/msg/PersonalityGrid

recorder:
  ros__parameters:
    use_sim_time: true    # unstamped messages before the first stamp are logged at sim time 0

sim_node:
  ros__parameters:
    clock_mode: lockstep
    lockstep_timeout_s: 1.0
    lockstep_wait_for_estimator: true   # every step's beliefs are in the bag before the world moves on
    motion_model: learned               # the paper's main experiments: humans move by the learned model...
    heading_noise_rad: 0.5235987755982988  # ...with N(0, (pi/6)^2) noise on their heading

estimator_node:
  ros__parameters:
    use_sim_time: true
    forget_after_s: 0.0   # the simulator never reuses an id: keep everyone's belief while they are out of view
    scenario: room        # set from run.scenario: the map the rays are cast in
    grid: prior           # prior (M representative personalities) or categories
    num_personalities: 27
    likelihood: robust    # robust (default: heavy-tailed speed + heading), speed_heading, gaussian (velocity error) or cosine (the paper's)
    goal_hypotheses: 12   # the simulated crowd detours toward goals the robot cannot see: integrate the goal out (README: "The unknown goal")
    robot_distance_bands: false   # learned-model humans react to the robot by the model itself: no wider errors near it (README: "Robot-distance bands")
    crowd_level: false    # true: only category proportions leave the node

planner_node:
  ros__parameters:
    # wall time (not use_sim_time): its wait for the step's beliefs must tick while lock-step holds the sim clock
    scenario: room        # set from run.scenario
    mode: active          # active, inactive (w_active = 0) or comfort; make run runs active and inactive
    robot_distance_bands: false   # as the estimator's: the learned-model humans' errors do not grow near the robot
