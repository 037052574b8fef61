<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dkmpc_model</name>
  <version>0.1.0</version>
  <description>Deep Koopman and RBF Koopman models of the arm: data collection, training from bags, scoring, the encoder service.</description>
  <maintainer email="dkmpc@example.org">dkmpc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>dkmpc_msgs</exec_depend>
  <exec_depend>dkmpc_common</exec_depend>
  <exec_depend>dkmpc_ros</exec_depend>
  <exec_depend>chordata_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-torch</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
