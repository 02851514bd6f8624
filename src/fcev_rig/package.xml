<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fcev_rig</name>
  <version>0.1.0</version>
  <description>Rig emulator of the FCEV distributed test platform: a powertrain component (the fuel cell system, the battery pack on a cycler, the in-wheel motors, the road load on a chassis dynamometer) as a bench process with its own parameters, actuator lag, rate limit, sensor noise and quantisation.</description>
  <maintainer email="maintainers@fcev-platform.org">FCEV platform maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>fcev_msgs</exec_depend>
  <exec_depend>fcev_common</exec_depend>
  <exec_depend>fcev_site1</exec_depend>
  <exec_depend>fcev_site2</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
