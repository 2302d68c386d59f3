<?xml version="1.0"?>
<package format="3">
  <name>crowd_wiring</name>
  <version>0.1.0</version>
  <description>The wiring every node shares: the graph's topic names and QoS profiles, configs as described frozen dataclasses, their ROS parameters, and the one main() of every node.</description>
  <maintainer email="dev@crowd-personality.org">Crowd Personality Team</maintainer>
  <license>Apache-2.0</license>

  <!-- Python libraries (numpy, rosbags, ...) come from the workspace's requirements.txt. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
