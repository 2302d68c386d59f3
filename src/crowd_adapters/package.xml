<?xml version="1.0"?>
<package format="3">
  <name>crowd_adapters</name>
  <version>0.1.0</version>
  <description>Adapters from people trackers (SPENCER, HuNavSim, leg_tracker, people_msgs) to crowd_msgs/TrackedAgentArray: a ROS-free core (id mapping, velocity filter, type filter) and one thin node per tracker.</description>
  <maintainer email="dev@crowd-personality.org">Crowd Personality Team</maintainer>
  <license>Apache-2.0</license>

  <!-- Python libraries (numpy) come from the workspace's requirements.txt. -->
  <exec_depend>crowd_wiring</exec_depend>
  <exec_depend>personality_estimator</exec_depend>
  <exec_depend>crowd_msgs</exec_depend>
  <exec_depend>spencer_tracking_msgs</exec_depend>
  <exec_depend>hunav_msgs</exec_depend>
  <exec_depend>leg_tracker</exec_depend>
  <exec_depend>people_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
