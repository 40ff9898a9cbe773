<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maglev_common</name>
  <version>0.1.0</version>
  <description>The tools the simulated plate and the controllers share: how kernels are compiled and cached, the sampling and configuration parameters, the plate and magnet model of Table 2, and the stages' state records.</description>
  <maintainer email="maintainers@maglev-project.org">maglev maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
