<?xml version="1.0"?>
<package format="3">
  <name>personality_estimator</name>
  <version>0.1.0</version>
  <description>Bayesian estimation of Eysenck PEN personalities from tracked people: the learned behaviour model, the batched belief filter and its ROS node.</description>
  <maintainer email="dev@crowd-personality.org">Crowd Personality Team</maintainer>
  <license>Apache-2.0</license>

  <!-- Python libraries (numpy, torch, ...) come from the workspace's requirements.txt. -->
  <exec_depend>crowd_wiring</exec_depend>
  <exec_depend>crowd_bags</exec_depend>
  <exec_depend>crowd_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
