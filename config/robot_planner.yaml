# planner_node on a real robot (differential base, Nav2-style localisation and goals):
#   python -m active_planner.planner_node --ros-args --params-file config/robot_planner.yaml \
#     -r robot/odom:=/odom -r tracked_agents:=/people/tracks -r cmd_vel:=/cmd_vel
# (the remaps name your robot's topics; goal_pose and amcl_pose already match RViz and Nav2's AMCL).
# Every parameter not listed keeps its default (README, "Parameters", planner_node).
planner_node:
  ros__parameters:
    map_topic: /map                # the walls the plans keep clear of: the building's map (latched OccupancyGrid)
    sync: latest                   # plan the newest odometry on the newest tracks; drop and count older odometries
    stale_after_s: 0.5             # stop while robot/odom or tracked_agents are older than this (node clock)
    time_budget_s: 0.25            # a command goes out at most this long after its odometry arrived
    planning_frame: map            # odometry pose, tracks, goal and robot pose must be in it
    robot_pose_source: pose        # position and yaw from amcl_pose (map); velocity from the odometry's twist
    base_frame_id: base_link       # the odometry's child frame, and the command's frame_id
    command_type: twist_stamped    # geometry_msgs/TwistStamped, stamped with its odometry's stamp
    drive: differential            # no lateral velocity; candidates costed as the unicycle follows them
    max_speed_mps: 0.8             # linear speed limit of every candidate and of the command (m/s)
    max_yaw_rate_rps: 1.5          # yaw-rate limit (rad/s)
    max_linear_accel_mps2: 0.5     # command changes at most this fast (m/s^2)
    max_angular_accel_rps2: 2.0    # (rad/s^2)
    goal_source: pose              # goal_pose (RViz "2D Goal Pose"); path: follow goal_path; patrol: the scenario's loop
    goal_tolerance_m: 0.4          # arrival (planner/arrived true) within this distance; then the robot holds
