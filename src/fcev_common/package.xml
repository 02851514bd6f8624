<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fcev_common</name>
  <version>0.1.0</version>
  <description>Node-side utilities shared by the FCEV platform's nodes: QoS profiles, the lock-step stepping protocol, parameter declaration and the node entry point.</description>
  <maintainer email="maintainers@fcev-platform.org">FCEV platform maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>fcev_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- managed nodes and the sites' e-stop input -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- site_launch: only the launch files need these -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
