<?xml version="1.0"?>
<package format="3">
  <name>crowd_tools</name>
  <version>0.1.0</version>
  <description>Tooling above the graph: the run orchestrator, evaluation from bags, the paper's experiments, their metrics and figures, and the learning pipeline's training set and calibration.</description>
  <maintainer email="dev@crowd-personality.org">Crowd Personality Team</maintainer>
  <license>Apache-2.0</license>

  <!-- Python libraries (numpy, rosbags, ...) come from the workspace's requirements.txt. -->
  <exec_depend>crowd_wiring</exec_depend>
  <exec_depend>crowd_bags</exec_depend>
  <exec_depend>personality_estimator</exec_depend>
  <exec_depend>crowd_sim_node</exec_depend>
  <exec_depend>active_planner</exec_depend>
  <exec_depend>rclpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
