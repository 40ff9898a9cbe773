<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maglev_bringup</name>
  <version>0.1.0</version>
  <description>Configuration, launcher, experiment scenarios, recording and analysis for the maglev graph; the `maglev` command.</description>
  <maintainer email="maintainers@maglev-project.org">maglev maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>maglev_msgs_py</exec_depend>
  <exec_depend>maglev_common</exec_depend>
  <exec_depend>maglev_control</exec_depend>
  <exec_depend>maglev_plant_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
