<?xml version="1.0"?>
<package format="3">
  <name>active_planner</name>
  <version>0.1.0</version>
  <description>Robot controllers: a waypoint patrol and the active planner that moves to reduce the uncertainty of personality beliefs.</description>
  <maintainer email="dev@crowd-personality.org">Crowd Personality Team</maintainer>
  <license>Apache-2.0</license>

  <!-- Python libraries (numpy, torch, scipy, ...) come from the workspace's requirements.txt. -->
  <exec_depend>crowd_wiring</exec_depend>
  <exec_depend>personality_estimator</exec_depend>
  <exec_depend>crowd_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
