<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dkmpc_common</name>
  <version>0.1.0</version>
  <description>The rclpy-free code every dkmpc package shares: settings dataclasses (the source of every node's parameters), ROS parameter files read and written, --help, message &lt;-&gt; numpy conversions with one stamp convention (rclpy or rosbags messages), the topic names, the arm's geometry.</description>
  <maintainer email="dkmpc@example.org">dkmpc developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the message modules conversions.py builds and reads (imported on first use; rosbags types work too) -->
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>dkmpc_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
