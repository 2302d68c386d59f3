<?xml version="1.0"?>
<package format="3">
  <name>crowd_study</name>
  <version>0.1.0</version>
  <description>The paper's user study as software: the browser game (a key-driven player among the simulated crowd and the robot), its session recording, synthetic participants (bots) and the study's statistics.</description>
  <maintainer email="dev@crowd-personality.org">Crowd Personality Team</maintainer>
  <license>Apache-2.0</license>

  <!-- Python libraries (numpy, scipy, scikit-learn, pingouin, matplotlib) come from requirements.txt. -->
  <exec_depend>crowd_msgs</exec_depend>
  <exec_depend>crowd_wiring</exec_depend>
  <exec_depend>crowd_bags</exec_depend>
  <exec_depend>personality_estimator</exec_depend>
  <exec_depend>crowd_sim_node</exec_depend>
  <exec_depend>crowd_tools</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
