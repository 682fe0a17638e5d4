<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fdi_supervisor</name>
  <version>0.1.0</version>
  <description>Residual evaluation, adaptive thresholds, fault isolation and the /fdi/diagnosis publisher.</description>
  <maintainer email="sil-fdi@example.com">SIL FDI maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>uio_bank</exec_depend>
  <exec_depend>building_sim</exec_depend>
  <exec_depend>lqr_controller</exec_depend>  <!-- building_sim.simulation.simulate closes the loop with its LQR -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
