<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dkmpc_ros</name>
  <version>0.1.0</version>
  <description>The rclpy glue every dkmpc node uses: parameters declared from a settings dataclass (dkmpc_common), QoS profiles by role, the node main, the process harness.</description>
  <maintainer email="dkmpc@example.org">dkmpc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>dkmpc_common</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
