<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ppsr_ros</name>
  <version>0.1.0</version>
  <description>Predictive state representations with priors (P-PSR) for ROS 2: simulated worlds, an MCAP recorder, offline learning from bags, and a runtime node that tracks the belief and acts by value iteration.</description>
  <maintainer email="ppsr-ros@example.com">ppsr_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- what the code imports (ppsr_ros/, sim_nodes/) -->
  <depend>rclpy</depend>
  <depend>ppsr_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>diagnostic_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>lifecycle_msgs</depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <!-- Not in rosdep's base keys on every distribution: install with pip (see README). -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
