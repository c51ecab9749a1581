<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>piezo_ros</name>
  <version>0.1.0</version>
  <description>Piezoelectric micro/nano-positioning and micromanipulation for ROS 2: simulated piezo stage and
    microgripper, DSMC/IODSMC/MPOIDSMC position control (Xu and Tan 2016), force observer,
    grasp-hold-release supervisor, rosbag tools and sim-vs-real mismatch diagnosis.</description>
  <maintainer email="piezo-ros@example.org">piezo_ros developers</maintainer>
  <license file="LICENSE">Apache-2.0</license>

  <url type="repository">https://example.org/piezo_ros</url>
  <url type="bugtracker">https://example.org/piezo_ros/issues</url>

  <!-- rclpy.experimental.EventsExecutor as the nodes use it: rclpy 7.1.4 (Jazzy) or later. -->
  <exec_depend version_gte="7.1.4">rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>piezo_msgs</exec_depend>
  <!-- The same lower bounds as requirements.txt (the pip-only install). -->
  <exec_depend version_gte="2.0">python3-numpy</exec_depend>
  <exec_depend version_gte="1.13">python3-scipy</exec_depend>
  <exec_depend version_gte="6.0">python3-yaml</exec_depend>
  <exec_depend version_gte="3.8">python3-matplotlib</exec_depend>
  <!-- rosbags (bag I/O) has no rosdep key: pip install "rosbags>=0.11.9" (see README.md). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
