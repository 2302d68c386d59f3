<?xml version="1.0"?>
<package format="3">
  <name>crowd_bags</name>
  <version>0.1.0</version>
  <description>Bags: the pure rosbag2 MCAP library (write, read, recover), the recorder node and the importer of pedestrian track files.</description>
  <maintainer email="dev@crowd-personality.org">Crowd Personality Team</maintainer>
  <license>Apache-2.0</license>

  <!-- Python libraries (numpy, rosbags, ...) come from the workspace's requirements.txt. -->
  <exec_depend>crowd_msgs</exec_depend>
  <exec_depend>crowd_wiring</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
